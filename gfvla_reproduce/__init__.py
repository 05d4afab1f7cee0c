"""The paper's four experiments (GF-VLA, arXiv 2508.05342) re-run in the simulated block world, where ground
truth is exact: simulated human demonstrations are recorded, converted into enriched LeRobot datasets, scored
(Exp I graphs and segments, Exp II plans) and their plans executed by the dual-arm robot as behaviour trees in
the demo's own layout and in new ones (Exp III grasp / place, Exp IV long-horizon), with ablations. `gfvla
reproduce` runs it.
"""
