"""Files a person names on the command line for us to write (`view --save`, `curate --report`).

We write them under a temporary name and rename it over the final path. A rename replaces whatever
is there, so before writing (and again just before the rename) the path is checked: it must be a
regular file or not exist yet (a FIFO, a device such as /dev/full or a folder is refused, not turned
into a regular file), and it must not lie inside a folder whose files are ours (the workspace, an
export), where a recording written over a file of `catalog/episodes/` would destroy the catalog.
A symlink to a regular file is followed: the file it points to is replaced, the link kept.
"""

import os
import stat
import uuid
from collections.abc import Iterable
from pathlib import Path

from core.errors import ActivescaleError

_KINDS = {
    stat.S_ISDIR: "a folder",
    stat.S_ISFIFO: "a FIFO (named pipe)",
    stat.S_ISCHR: "a character device",
    stat.S_ISBLK: "a block device",
    stat.S_ISSOCK: "a socket",
}


class OutputPathError(ActivescaleError, ValueError):
    """An output path that is not a regular file, or lies inside a folder we must not write into."""


def _kind(mode: int) -> str | None:
    """What a non-regular file is ("a FIFO (named pipe)"), None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    return next((name for test, name in _KINDS.items() if test(mode)), "not a regular file")


def checked_output(
    path: str | os.PathLike[str], what: str, keep_out: Iterable[tuple[str, os.PathLike[str]]] = ()
) -> Path:
    """The file to write for `path` (links followed), refused with an `OutputPathError` naming `what`
    when it exists and is not a regular file, when its folder is a file, or when it lies inside one of
    `keep_out` ((label, folder) pairs such as ("the workspace", root))."""
    given = Path(path)
    target = given.resolve()  # strict=False: a file (or folders) still to be made
    for label, folder in keep_out:
        root = Path(folder).resolve()
        if target == root or target.is_relative_to(root):
            raise OutputPathError(
                f"{what} {given}: inside {label} {root}; its files are not overwritten: write elsewhere"
            )
    try:
        kind = _kind(target.stat().st_mode)
    except FileNotFoundError:
        kind = None
    except NotADirectoryError:
        kind = None  # a parent is a file: found below
    except OSError as exc:
        raise OutputPathError(f"{what} {given}: cannot be examined ({exc.strerror or exc})") from exc
    if kind is not None:
        raise OutputPathError(f"{what} {given}: {kind}, not a regular file; give the path of a file to write")
    for parent in target.parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputPathError(f"{what} {given}: {parent} is a file, not a folder")
            break
    return target


def replace_checked(tmp: Path, final: Path, what: str) -> None:
    """`os.replace(tmp, final)` after checking again that `final` is (still) a regular file or absent."""
    try:
        kind = _kind(os.stat(final).st_mode)
    except FileNotFoundError:
        kind = None
    if kind is not None:
        raise OutputPathError(f"{what} {final}: {kind}, not a regular file; give the path of a file to write")
    os.replace(tmp, final)


def write_output_text(
    text: str, path: str | os.PathLike[str], what: str, keep_out: Iterable[tuple[str, os.PathLike[str]]] = ()
) -> Path:
    """Write `text` to the checked path (`checked_output`) atomically: a temporary sibling, then
    `replace_checked`. Returns the file written."""
    target = checked_output(path, what, keep_out)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    try:
        tmp.write_text(text)
        replace_checked(tmp, target, what)
    finally:
        tmp.unlink(missing_ok=True)
    return target
