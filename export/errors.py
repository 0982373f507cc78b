"""The errors of the export stage (all `ActivescaleError`s: the CLI prints one line and exits 2)."""

from core.errors import ActivescaleError


class ExportError(ActivescaleError, RuntimeError):
    """The workspace cannot be exported (missing frames or media, inconsistent episodes)."""


class EpisodeExportError(ExportError):
    """One episode cannot be exported; the message names the episode and the file."""

    def __init__(self, message: str, *, path: str, episode: str) -> None:
        super().__init__(message)
        self.path, self.episode = path, episode  # executors report a located error as it is
