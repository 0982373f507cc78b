"""What can be wrong with a LeRobot dataset or its robot entry, one class per kind of problem."""

from ingest.errors import IngestError


class LerobotError(IngestError):
    """Base of every LeRobot ingest error."""


class RobotSettingsError(LerobotError):
    """A robots settings file that is missing, not valid TOML, or has a bad entry (exit 2)."""


class UnknownRobotError(LerobotError):
    """A dataset whose robot_type no entry names, or whose entry has no URDF: the message says how to add it."""


class DatasetLayoutError(LerobotError):
    """Not the LeRobot layout its codebase_version promises: a meta file, parquet or mp4 missing or
    unreadable, or a mapped camera key that is not a video feature of the dataset."""


class AnnotationError(LerobotError):
    """A subtask/scene/motion index outside its annotations/*.jsonl vocabulary, or a bad vocabulary line."""


class MissingColumnError(LerobotError):
    """A parquet column an end-effector entry requires (its pose_state) is absent."""


class PoseValueError(LerobotError):
    """An end-effector pose or gripper value that is NaN/inf, a non-unit quaternion, or a column of the wrong width."""


class JointValueError(LerobotError):
    """A joint or gripper value that is NaN/inf, or a vector narrower than the entry's indices."""


class JointNamesError(LerobotError):
    """A joint column whose names (meta/info.json) are not the joints the entry reads at those indices:
    another robot, another layout (an activescale export holds 23-D poses) or an entry to fix."""


class KinematicsError(LerobotError):
    """A URDF that cannot be read, or a joint or tool frame it does not have."""
