"""activescale: egocentric human and robot recordings → one schema → sharded LeRobot datasets."""

__version__ = "0.1.0"
