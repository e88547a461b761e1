"""Paired A/B timing of two pinddp source trees on the bench's gait (and arm) problems.

    python scripts/ab_gaits.py TREE_A TREE_B [--problems talos_jumping,talos_walking] [--pairs 8] [--reps 3]
                               [--python-a PY] [--python-b PY]

TREE_A and TREE_B are checkouts (e.g. `git worktree add /tmp/old <commit>`). Each pair
runs one process per tree, in alternating order; a process imports pinddp from its tree,
builds each problem (a gait of pinddp.bench.gaits.GAIT_TASKS, without Crocoddyl, or an arm
task of pinddp.bench.arms.ARM_TASKS at the bench's T = 100: talos_arm, panda, kinova),
solves it once to warm up and reports the best of --reps FDDP solves (process CPU time). This machine's
speed drifts by up to 2x within minutes, so the figure printed is the median over the
pairs of the ratio B / A (and its range), not a ratio of medians.

--python-a / --python-b run a side under another interpreter (default: this one), e.g.
the same tree under the venvs of two Pinocchio versions:
`python scripts/ab_gaits.py . . --python-b /path/to/pin41-venv/bin/python`.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

_CHILD = r"""
import json, sys, time
sys.path.insert(0, sys.argv[1])
import pinddp
assert pinddp.__file__.startswith(sys.argv[1]), pinddp.__file__
from pinddp.bench.arms import ARM_TASKS, build_pinddp
from pinddp.bench.gaits import GAIT_TASKS, build
from pinddp.solvers.fddp import FDDP
out = {}
for name in sys.argv[2].split(","):
    if name in ARM_TASKS:
        problem, th_stop = build_pinddp(ARM_TASKS[name].with_horizon(100)), 1e-9
    else:
        problem, th_stop = build(GAIT_TASKS[name], with_croc=False)[0], GAIT_TASKS[name].th_stop
    FDDP(problem, th_stop=th_stop).solve(*problem.initial_guess())
    best = float("inf")
    for _ in range(int(sys.argv[3])):
        t = time.process_time()
        res = FDDP(problem, th_stop=th_stop).solve(*problem.initial_guess())
        best = min(best, time.process_time() - t)
    out[name] = [1e3 * best, res.iterations, res.cost]
import pinocchio
out["_pinocchio"] = pinocchio.__version__
print(json.dumps(out))
"""


def _run(python: str, tree: str, problems: str, reps: int) -> dict:
    done = subprocess.run([python, "-c", _CHILD, os.path.abspath(tree), problems, str(reps)],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tree_a")
    ap.add_argument("tree_b")
    ap.add_argument("--problems", "--gaits", dest="problems", default="talos_jumping,talos_walking")
    ap.add_argument("--pairs", type=int, default=8)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--python-a", default=sys.executable)
    ap.add_argument("--python-b", default=sys.executable)
    a = ap.parse_args(argv)
    runs = {"A": [], "B": []}
    for i in range(a.pairs):
        order = ("A", "B") if i % 2 else ("B", "A")
        for tag in order:
            side = (a.python_a, a.tree_a) if tag == "A" else (a.python_b, a.tree_b)
            runs[tag].append(_run(*side, a.problems, a.reps))
    print(f"pinocchio: A {runs['A'][0]['_pinocchio']}, B {runs['B'][0]['_pinocchio']}")
    for name in a.problems.split(","):
        ta = [r[name][0] for r in runs["A"]]
        tb = [r[name][0] for r in runs["B"]]
        ratios = [b / x for x, b in zip(ta, tb)]
        same = {round(r[name][2], 6) for r in runs["A"] + runs["B"]}
        print(f"{name:18s} A median {statistics.median(ta):7.1f} ms  B median {statistics.median(tb):7.1f} ms  "
              f"B/A per pair: median {statistics.median(ratios):.3f} [{min(ratios):.3f}, {max(ratios):.3f}]"
              f"  iterations A {runs['A'][0][name][1]} B {runs['B'][0][name][1]}, costs {sorted(same)}")


if __name__ == "__main__":
    main()
