"""Findings about a finished dataset: `gfvla validate` (LeRobot's invariants, the gfvla columns, values,
videos) and `gfvla score` (perception against the ground truth a source carries)."""
