"""What can be wrong with a RoboCOIN (LeRobot v2.1) dataset, one class per kind of problem."""

from ingest.errors import IngestError


class RobocoinError(IngestError):
    """Base of every RoboCOIN ingest error."""


class PlatformFileError(RobocoinError):
    """A platforms TOML file that is missing, not valid TOML, or has a bad entry."""


class UnknownPlatformError(RobocoinError):
    """A dataset whose `robot_type` has no entry in the platforms file."""


class DatasetLayoutError(RobocoinError):
    """The folder is not the LeRobot v2.1 layout expected: a meta file, parquet or mp4 is missing or
    unreadable, or a mapped camera key is not a video feature of the dataset."""


class MissingColumnError(RobocoinError):
    """A parquet column the platform entry requires (the end-effector pose state) is absent."""


class PoseValueError(RobocoinError):
    """A pose or gripper value that is NaN/inf, or a column of the wrong width."""


class AnnotationError(RobocoinError):
    """A subtask/scene/motion index that is outside its annotations/*.jsonl vocabulary."""
