"""How an episode's mp4 is placed in a shard when it is used as it is (no re-mux).

`--videos link` (the default): a hard link, no bytes copied. A link to the workspace's own media
shares its inode, so the file is made read-only (mode 0444, for the workspace and the export alike):
a tool that writes in place fails instead of changing the workspace's media through the export.
`--videos copy`: an independent, writable file (core.clone: a reflink where the filesystem has them,
else a kernel or byte copy). Either way a file on another filesystem is copied.
"""

import os
from pathlib import Path

from core.clone import copy_file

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
