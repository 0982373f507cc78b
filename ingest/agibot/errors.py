"""What can be wrong with an AgiBot World episode, one class per kind of problem."""

from ingest.errors import IngestError


class AgibotError(IngestError):
    """Base of every AgiBot ingest error."""


class AgibotConfigError(AgibotError):
    """The --settings file is missing, not TOML, or has a bad value."""


class MissingFileError(AgibotError):
    """An episode file the converter needs (proprio_stats.h5, a mapped camera) is not in the release."""


class H5LayoutError(AgibotError):
    """proprio_stats.h5 is unreadable, or a key is missing or has the wrong shape."""


class ActionLongerThanStateError(AgibotError):
    """An action array has more rows than the state (a known dirty AgiBot episode kind)."""


class SimulatedDataError(AgibotError):
    """A DigitalWorld (simulation) file: 34 joints, wxyz quaternions, float seconds — not real data."""


class TarMemberError(AgibotError):
    """A tar shard member whose name is absolute, climbs out with '..', or is a link, or a file or folder
    of an extracted release that is a link to outside ROOT: refused."""


class CameraParameterError(AgibotError):
    """A camera JSON that is not valid or disagrees with the episode (e.g. extrinsics count != frames)."""


class ReleaseFileError(AgibotError):
    """A release file that cannot be read at all: a `.tar` shard (truncated, empty, compressed) or a
    task_info JSON. Its episodes fail with this; the other shards are ingested."""
