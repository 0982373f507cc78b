"""What can be wrong with an Aria recording, one class per kind of problem."""

from ingest.errors import IngestError


class AriaError(IngestError):
    """Base of every Aria ingest error."""


class AriaConfigError(AriaError):
    """The --settings file is missing, not TOML, or has a bad value."""


class VrsReadError(AriaError):
    """A `.vrs` file projectaria_tools cannot open, without the RGB stream or its calibration, with no
    frames, or with a frame that does not decode to the stream's size."""


class FrameTimestampError(AriaError):
    """RGB frames whose capture times repeat or go backwards."""


class MpsFileError(AriaError):
    """An MPS output that projectaria_tools reads no rows from (wrong columns, empty, not CSV/JSONL),
    that holds NaN/inf poses, or that the recording folder holds twice (which one is meant?)."""


class MpsMissingError(AriaError):
    """No closed_loop_trajectory.csv for the recording while `missing_trajectory = "fail"`."""


class AriaTimeRangeError(AriaError):
    """The VRS frames and an MPS output cover disjoint device-time ranges: the MPS outputs belong to
    another recording."""


class UnsafePathError(AriaError):
    """A `.vrs`, MPS output or task file that is a link to outside ROOT."""


class AriaDependencyError(AriaError):
    """projectaria-tools is not installed (it is installed apart, with --no-deps: see pyproject.toml)."""
