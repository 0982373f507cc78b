"""Errors shared by every converter. Each names the input file, the episode and the problem."""

import os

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


GIT_LFS_POINTER = b"version https://git-lfs.github.com/spec/v1"


def git_lfs_pointer(path: str | os.PathLike[str]) -> str | None:
    """A problem statement when `path` is a Git LFS pointer file rather than the data it stands for
    (a Hugging Face or GitHub dataset cloned without git-lfs), else None."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(GIT_LFS_POINTER))
    except OSError:
        return None
    if head != GIT_LFS_POINTER:
        return None
    return (
        f"{path} is a Git LFS pointer file, not the data (the dataset was cloned or downloaded without "
        "git-lfs): fetch the files with `git lfs pull` in the dataset's repository, or download it with "
        "`huggingface-cli download`"
    )
