"""Self-contained MeshCat HTML animations and their SVG report panel."""
