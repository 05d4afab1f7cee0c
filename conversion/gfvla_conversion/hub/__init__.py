"""The Hugging Face Hub: where a dataset argument points (a local folder or a Hub repo), the dataset card, and
`gfvla push` through LeRobot's own `push_to_hub`."""
