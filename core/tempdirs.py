"""Folders that live as long as this process: removed at its end, also through the CLI's fast exit.

Python's own exit clean-up (atexit, finalizers) does not run when a command ends with
`activescale.exit_now`, so a folder registered only there would be left in the temporary space on every
run. Folders made here are removed by `discard_process_folders`, which `exit_now` calls, and otherwise
by `tempfile.TemporaryDirectory`'s finalizer at a normal exit.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

_FOLDERS: dict[str, tempfile.TemporaryDirectory[str]] = {}


def process_folder(key: str, prefix: str) -> Path:
    """The folder kept under `key` for this process, made on first use in the temporary space."""
    if key not in _FOLDERS:
        _FOLDERS[key] = tempfile.TemporaryDirectory(prefix=prefix)
    return Path(_FOLDERS[key].name)


def discard_process_folders() -> None:
    """Remove every folder `process_folder` made (for a process that ends without Python's exit clean-up)."""
    while _FOLDERS:
        _FOLDERS.popitem()[1].cleanup()
