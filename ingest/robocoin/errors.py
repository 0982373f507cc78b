"""What can be wrong with a RoboCOIN (LeRobot v2.1) dataset, one class per kind of problem."""

from ingest.errors import IngestError
from ingest.lerobot.errors import AnnotationError, DatasetLayoutError, MissingColumnError, PoseValueError


class RobocoinError(IngestError):
    """Base of every RoboCOIN ingest error."""


class PlatformFileError(RobocoinError):
    """A platforms TOML file that is missing, not valid TOML, or has a bad entry."""


class UnknownPlatformError(RobocoinError):
    """A dataset whose `robot_type` has no entry in the platforms file."""


# What the shared LeRobot-format reading (ingest.lerobot) raises for a RoboCOIN release too: one class each.
__all__ = [
    "AnnotationError",
    "DatasetLayoutError",
    "MissingColumnError",
    "PlatformFileError",
    "PoseValueError",
    "RobocoinError",
    "UnknownPlatformError",
]
