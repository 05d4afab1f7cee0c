"""Readers of raw recordings and converters into LeRobot datasets (imported as `gfvla_conversion`)."""
