"""Errors shared by every converter. Each names the input file, the episode and the problem."""

from core.errors import ActivescaleError


class IngestError(ActivescaleError):
    """An input that cannot be turned into an episode. The other episodes carry on."""

    def __init__(self, problem: str, *, path: str | None = None, episode: str | None = None) -> None:
        self.problem = problem
        self.path = path
        self.episode = episode
        super().__init__(problem)

    def located(self, *, path: str | None = None, episode: str | None = None) -> "IngestError":
        """Fill in the file and episode where the raiser did not know them."""
        self.path = self.path or path
        self.episode = self.episode or episode
        return self

    def __str__(self) -> str:
        where = []
        if self.path and not self.problem.startswith(str(self.path)):  # not when the problem names it first
            where.append(str(self.path))
        if self.episode:
            where.append(f"episode {self.episode}")
        return ": ".join([*where, self.problem])


class VideoFileError(IngestError):
    """A camera file that is unreadable, truncated, or whose frame count differs from the state's."""


class InputNotFoundError(IngestError, FileNotFoundError):
    """A path given on the command line that does not exist."""
