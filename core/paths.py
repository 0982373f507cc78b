"""Paths named by input data (a settings file, a manifest, a dataset's metadata) kept inside their root.

One rule everywhere: the name is relative, has no `..` part, and — links resolved — the file it
reaches lies inside the root. A symlink inside the root that points outside is refused like `..`.
"""

import os
from pathlib import Path, PurePosixPath

from core.errors import ActivescaleError


class PathEscapeError(ActivescaleError, ValueError):
    """A path named by input data that is absolute, climbs with `..`, or resolves outside its root."""


def confined(root: str | os.PathLike, name: str | os.PathLike, what: str) -> Path:
    """`root / name`, refused (`PathEscapeError` naming `what`) when `name` is absolute, holds `..`
    or a NUL, or resolves (links followed) outside `root`."""
    text = os.fspath(name)
    if not text or "\x00" in text:
        raise PathEscapeError(f"{what}: {text!r} is not a file name")
    parts = PurePosixPath(text.replace("\\", "/")).parts
    if PurePosixPath(text).is_absolute() or os.path.isabs(text) or ".." in parts:
        raise PathEscapeError(f"{what}: {text!r} must be a relative path inside {root} without '..'")
    base = Path(root).resolve()
    path = Path(root, text)
    if not path.resolve().is_relative_to(base):
        raise PathEscapeError(f"{what}: {text!r} resolves to {path.resolve()}, outside {base}")
    return path


def resolved_inside(root: str | os.PathLike, path: str | os.PathLike, what: str) -> Path:
    """`path` itself (not a name under `root`), refused when it resolves outside `root`: a folder
    or file met while walking `root` that is a link to somewhere else."""
    base = Path(root).resolve()
    real = Path(path).resolve()
    if not real.is_relative_to(base):
        raise PathEscapeError(f"{what}: {path} is a link to {real}, outside {base}")
    return Path(path)
