"""How an episode's mp4 is placed in a shard when it is used as it is (no re-mux).

`--videos link` (the default): a hard link, no bytes copied. A link to the workspace's own media
shares its inode, so the file is made read-only (mode 0444, for the workspace and the export alike):
a tool that writes in place fails instead of changing the workspace's media through the export.
`--videos copy`: an independent, writable file: a reflink (copy-on-write) where the filesystem has
them (FICLONE: Btrfs, XFS, …), else a kernel copy (`copy_file_range`), else a byte copy.
Either way a file on another filesystem is copied.
"""

import fcntl
import os
import shutil
from pathlib import Path

FICLONE = 0x40049409  # linux/fs.h: _IOW(0x94, 9, int)
READ_ONLY = 0o444


def place_video(source: Path, dest: Path, mode: str, shared: bool) -> str:
    """Put `source` at `dest`; `shared`: `source` is the workspace's media (not a file of our own).
    Returns how: "link", "reflink", "copy"."""
    if mode == "copy" and shared:
        return copy_file(source, dest)
    try:
        os.link(source, dest)
    except OSError:  # another filesystem
        return copy_file(source, dest)
    if shared:
        os.chmod(dest, READ_ONLY)  # the workspace's file too: one inode
    return "link"


def copy_file(source: Path, dest: Path) -> str:
    """An independent copy of `source` at `dest` (writable): a reflink where possible."""
    with open(source, "rb") as src, open(dest, "wb") as dst:
        try:
            fcntl.ioctl(dst.fileno(), FICLONE, src.fileno())
            return "reflink"
        except OSError:
            pass
        size, copied = os.fstat(src.fileno()).st_size, 0
        try:
            while copied < size:
                step = os.copy_file_range(src.fileno(), dst.fileno(), size - copied)
                if step == 0:
                    break
                copied += step
        except OSError:
            copied = -1
        if copied != size:
            src.seek(0)
            dst.seek(0)
            dst.truncate()
            shutil.copyfileobj(src, dst, 1 << 20)
    return "copy"
