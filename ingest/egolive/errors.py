"""What can be wrong with an EgoLive episode folder, one class per kind of problem.

The layout they are checked against is the project's assumption (see `ingest/egolive/settings.toml`),
not EgoLive's published format, so a message names the layout key involved where that helps a user
adapt the layout to the real release.
"""

from ingest.errors import IngestError


class EgoliveError(IngestError):
    """Base of every EgoLive ingest error."""


class LayoutFileError(EgoliveError):
    """The --settings file is missing, not TOML, or has a bad value."""


class MissingFileError(EgoliveError):
    """A file the layout names (left.mp4, camera_pose.csv, hands.h5, ...) is not in the episode folder."""


class MissingKeyError(EgoliveError):
    """A key or column the layout names is absent from calib.json, meta.json, subtasks.json, hands.h5
    or a CSV header."""


class FileFormatError(EgoliveError):
    """A file that cannot be parsed (not JSON / HDF5 / CSV) or an array with the wrong shape or type."""


class NonUnitQuaternionError(EgoliveError):
    """A zero, non-finite or non-unit quaternion (or non-finite position) on a row marked valid."""


class NonMonotonicTimestampError(EgoliveError):
    """Timestamps (frames, camera trajectory or hands) that repeat or go backwards."""


class FrameCountMismatchError(EgoliveError):
    """The left video's frame count disagrees with the frame timestamps or the per-frame hand rows."""


class TrajectoryCoverageError(EgoliveError):
    """A camera trajectory with no row inside the video's time range (empty, or another clock)."""


class FrameRateError(EgoliveError):
    """A source fps that is not a whole multiple of the target fps (frames are taken by selection)."""


class UnsafePathError(EgoliveError):
    """A file or episode folder that leads out of where it must lie: a `[files]` name or a link that
    resolves outside its episode folder, an episode folder that is a link to outside ROOT."""


class CorruptVideoError(EgoliveError):
    """A video that cannot be opened, is truncated, or fails to decode."""
