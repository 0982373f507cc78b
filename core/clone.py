"""An independent copy of a file, as cheap as the filesystem allows, never a link to it.

A reflink (copy-on-write clone, FICLONE: Btrfs, XFS, …) shares blocks until either file is written, so
it costs no space or time and an edit of one never reaches the other; else a kernel copy
(`copy_file_range`, which some filesystems and NFS serve without moving bytes through this process);
else a byte copy. A hard link is what this is not: it is the same file, so writing either one writes
both (a user's raw download changed through the workspace, or the reverse).
"""

import fcntl
import os
import shutil

FICLONE = 0x40049409  # linux/fs.h: _IOW(0x94, 9, int)


def copy_file(source: str | os.PathLike[str], dest: str | os.PathLike[str]) -> str:
    """`source`'s bytes at `dest` (created or replaced), as an independent file. Returns how:
    "reflink" or "copy"."""
    with open(source, "rb") as src, open(dest, "wb") as dst:
        try:
            fcntl.ioctl(dst.fileno(), FICLONE, src.fileno())
            return "reflink"
        except OSError:  # not supported here, or another filesystem
            pass
        size, copied = os.fstat(src.fileno()).st_size, 0
        try:
            while copied < size:
                step = os.copy_file_range(src.fileno(), dst.fileno(), size - copied)
                if step == 0:
                    break
                copied += step
        except OSError:  # EXDEV on older kernels, EINVAL on some filesystems
            copied = -1
        if copied != size:
            src.seek(0)
            dst.seek(0)
            dst.truncate()
            shutil.copyfileobj(src, dst, 8 << 20)
    return "copy"
