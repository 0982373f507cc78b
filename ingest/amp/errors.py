"""What can be wrong with an AMP bag, one class per kind of problem."""

from ingest.errors import IngestError


class AmpError(IngestError):
    """Base of every AMP ingest error."""


class RigError(AmpError):
    """The rig file is missing a key, has a bad value, or names an unknown kinematic variant."""


class BagReadError(AmpError):
    """The bag cannot be opened or read to its end (truncated, corrupt, unknown storage)."""


class MissingTopicError(AmpError):
    """A topic the rig requires is not in the bag, or holds a message type we cannot use."""


class CameraInfoError(AmpError):
    """CameraInfo is missing or disagrees with its image stream."""


class ImageEncodingError(AmpError):
    """An image whose encoding or compression format is unknown, or whose bytes do not decode."""


class JointValueError(AmpError):
    """A joint reading that is NaN, out of its limits, or of the wrong length."""


class TimestampError(AmpError):
    """Timestamps that repeat, go backwards, or do not overlap between streams."""


class EpisodeTooShortError(AmpError):
    """Fewer than the minimum seconds of data common to every required stream."""
