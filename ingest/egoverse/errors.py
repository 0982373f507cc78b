"""What can be wrong with an EgoVerse episode, one class per kind of problem."""

from ingest.errors import IngestError


class EgoverseError(IngestError):
    """Base of every EgoVerse ingest error."""


class EgoverseConfigError(EgoverseError):
    """The --settings file is missing, not TOML, or has a bad value."""


class ZarrLayoutError(EgoverseError):
    """The Zarr group cannot be opened, a required array or attr is missing, or shapes disagree
    (e.g. total_frames larger than the arrays)."""


class ZarrDataError(EgoverseError):
    """An array's stored bytes that cannot be read: a shard or chunk failing its checksum, truncated,
    or not decoding with the array's codecs. The message names the array and its folder."""


class PoseQuaternionError(EgoverseError):
    """A tracked pose row (not the 1e9 sentinel, not all zeros) whose quaternion is zero or not unit."""


class ImageDecodeError(EgoverseError):
    """A JPEG blob that does not decode, or whose size differs from the episode's."""


class EmbodimentError(EgoverseError):
    """An embodiment string that is not a human one (EgoVerse also holds robot episodes)."""


class UnsafePathError(EgoverseError):
    """A `.zarr` group that is a link to outside ROOT, or holds a link that leads out of the group."""
