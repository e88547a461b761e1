"""`pinddp suite`: pinddp's version of every problem of Crocoddyl 3.2.1's example scripts,
solved next to Crocoddyl's own (the `bench` extra), in one table (docs/suite.md)."""
