"""A folder made read-only for a test, as a read-only mount is.

Tests often run as root, who writes through any mode bits: there the folder is bind-mounted onto
itself read-only (writes fail with EROFS, as on a real read-only mount); elsewhere its write bits are
cleared (EACCES). Where neither is possible (root without mount rights) the test is skipped.
"""

import os
import stat
import subprocess
from contextlib import contextmanager
from pathlib import Path

import pytest


def _chmod_tree(root: Path, writable: bool) -> None:
    for folder, dirs, files in os.walk(root):
        for name in [*dirs, *files, ""]:
            path = Path(folder, name) if name else Path(folder)
            mode = path.lstat().st_mode
            if stat.S_ISLNK(mode):
                continue
            bits = stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH
            path.chmod(stat.S_IMODE(mode) | stat.S_IWUSR if writable else stat.S_IMODE(mode) & ~bits)


@contextmanager
def read_only(root: Path):
    """`root` cannot be written inside the block (EROFS as root, EACCES otherwise)."""
    root = Path(root).resolve()
    if os.geteuid() != 0:
        _chmod_tree(root, writable=False)
        try:
            yield
        finally:
            _chmod_tree(root, writable=True)
        return
    done = subprocess.run(["mount", "--bind", str(root), str(root)], capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot make a read-only mount here (running as root): {done.stderr.strip()}")
    try:
        remount = subprocess.run(["mount", "-o", "remount,bind,ro", str(root)], capture_output=True, text=True)
        if remount.returncode != 0:
            pytest.skip(f"cannot remount read-only here: {remount.stderr.strip()}")
        probe = root / ".write-probe"
        with pytest.raises(OSError):
            probe.write_text("x")
        yield
    finally:
        subprocess.run(["umount", str(root)], check=True)
