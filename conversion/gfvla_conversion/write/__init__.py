"""An episode and its engine analysis -> an enriched LeRobot dataset: the rows, the writer (through
`LeRobotDataset`), how videos are encoded, the writer's imports in the background, and patches to a finalized
dataset that LeRobot has no API for."""
