"""A shard's videos: how an episode's mp4 is placed, stream-copied or re-encoded (all through core.video).

`--videos link` (the default): a hard link, no bytes copied. A link to the workspace's own media
shares its inode, so the file is made read-only (mode 0444, for the workspace and the export alike):
a tool that writes in place fails instead of changing the workspace's media through the export.
`--videos copy`: an independent, writable file (core.clone: a reflink where the filesystem has them,
else a kernel or byte copy). Either way a file on another filesystem is copied.

An mp4 whose timestamps are not at k/fps from 0 is re-muxed (packets copied, not re-encoded); a clip,
`--resize` or a lower `--fps` is re-encoded once, in the episode's piece (`reencode`).
"""

import os
from pathlib import Path
from typing import Any

from core.clone import copy_file
from core.video import StreamCopyWriter, VideoError, codec_by_name, media_facts
from core.video import reencode as encode_frames
from core.workspace import Workspace
from export.errors import ExportError
from export.features import CHUNKS_SIZE, V21, VIDEO_FILE_SIZE_MB
from export.legacy import video_file
from export.options import reencode_codec
from schemas.manifest import FileDigest

READ_ONLY = 0o444
# of core.video.media_facts; `media_sha256` is None for a file an older activescale ingested
PIECE_VIDEO_FACTS = ("timestamps_on_grid", "image_histogram", "image_histogram_frames", "media_bytes", "media_sha256")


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


def reencode(
    source: Path, start: int, end: int, size: tuple[int, int], fps: int, codec: str, out: Path, step: int = 1
) -> Path:
    """Frames start, start + step, … < end of `source`, resized to `size` (H, W), encoded once into `out`.

    Frames are counted in decode order (the workspace's mp4s hold exactly one frame per row), so the
    result has exactly end − start frames or this raises.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    encoder = codec_by_name(reencode_codec(codec))
    written = encode_frames(source, out, fps, encoder, start=start, end=end, step=step, size=size)
    if written != len(range(start, end, step)):
        raise ExportError(f"{source}: has too few frames for the clip [{start}, {end}) (wrote {written})")
    return out


def workspace_video_facts(ws: Workspace, cam: dict[str, Any], frames: int, fps: int) -> dict[str, Any]:
    """Grid, histogram and digest facts of a workspace mp4: from the catalog when they were measured at
    ingest and the file has not changed size since; measured now otherwise (a demux and a few decodes).
    The recorded sha256 is trusted, not recomputed: a same-size edit since ingest then shows up in
    `--check`, which compares the exported file with it."""
    rel = cam["media_path"]
    recorded = (
        cam.get("timestamps_on_grid") is not None and cam.get("image_histogram") and cam.get("media_bytes") is not None
    )
    if recorded and cam["frame_count"] == frames and ws.storage.size(rel) == cam["media_bytes"]:
        return {k: cam.get(k) for k in PIECE_VIDEO_FACTS}
    try:
        with ws.local_path(rel) as media:
            facts = media_facts(media, frames, fps)
    except VideoError as exc:
        raise ExportError(str(exc)) from exc
    if facts["frame_count"] != frames:
        raise ExportError(f"{ws.join(rel)}: has {facts['frame_count']} video frames, the frame table has {frames} rows")
    return {k: facts[k] for k in PIECE_VIDEO_FACTS}


class VideoFiles:
    """One camera's `videos/<key>/chunk-XXX/file-YYY.mp4` sequence.

    Default: one file per episode, hard-linked (or copied) from the workspace when it already fits —
    the layout LeRobot's own aggregation writes with `concatenate_videos=False`; nothing is re-muxed.
    `concat=True`: episodes are re-muxed into files rolled over by size (LeRobot's default layout,
    fewer files for the Hub). `layout` v2.1: the same one file per episode, under v2.1's name.
    """

    def __init__(self, root: Path, key: str, fps: int, concat: bool = False, videos: str = "link") -> None:
        self.root, self.key, self.fps, self.concat, self.videos = root, key, fps, concat, videos
        self.chunk, self.file = 0, 0
        self.writer: StreamCopyWriter | None = None
        self.first_file: Path | None = None
        self.used = False
        self.layout = "v3.0"
        self.digests: dict[str, FileDigest] = {}  # placed whole: relative path -> its source's digest

    def _path(self) -> Path:
        if self.layout == V21:  # one file per episode: the file index is the episode's
            return self.root / video_file(self.key, self.chunk * CHUNKS_SIZE + self.file)
        return self.root / "videos" / self.key / f"chunk-{self.chunk:03d}" / f"file-{self.file:03d}.mp4"

    def _next_file(self) -> None:
        self.file += 1
        if self.file >= CHUNKS_SIZE:
            self.chunk, self.file = self.chunk + 1, 0

    def _columns(self, start: float, end: float) -> dict[str, Any]:
        """The episode's meta/episodes columns of this camera."""
        return {
            f"videos/{self.key}/chunk_index": self.chunk,
            f"videos/{self.key}/file_index": self.file,
            f"videos/{self.key}/from_timestamp": start,
            f"videos/{self.key}/to_timestamp": end,
        }

    def append(
        self, source: Path, expected_frames: int, on_grid: bool, shared: bool = False, digest: FileDigest | None = None
    ) -> dict[str, Any]:
        """Place one episode's mp4; `on_grid`: it holds `expected_frames` frames at k/fps from 0
        (measured when it entered the workspace, or by the episode's export stage); `shared`: it is
        the workspace's own file (`place_video`); `digest`: its size and sha256 as measured then,
        kept in `digests` when the file is placed whole (so its bytes need not be read again)."""
        if not self.concat:
            return self._place(source, expected_frames, on_grid, shared, digest)
        return self._append_concat(source, expected_frames)

    def _place(
        self, source: Path, expected_frames: int, on_grid: bool, shared: bool, digest: FileDigest | None
    ) -> dict[str, Any]:
        if self.used:
            self._next_file()
        self.used = True
        path = self._path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.first_file = self.first_file or path
        if on_grid:
            place_video(source, path, self.videos, shared)
            if digest is not None:
                self.digests[path.relative_to(self.root).as_posix()] = digest
        else:  # timestamps not at k/fps from 0: re-mux (packets still copied, not re-encoded)
            writer = StreamCopyWriter(path, self.fps)
            try:
                writer.append(source)
            finally:
                writer.close()
            if writer.frames != expected_frames:
                raise ExportError(
                    f"{source}: has {writer.frames} video frames, the frame table has {expected_frames} rows"
                )
        return self._columns(0.0, expected_frames / self.fps)

    def _append_concat(self, source: Path, expected_frames: int) -> dict[str, Any]:
        if self.writer is not None and self.writer.size_bytes() + source.stat().st_size > VIDEO_FILE_SIZE_MB << 20:
            self.writer.close()
            self.writer = None
            self._next_file()
        if self.writer is None:
            path = self._path()
            path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = StreamCopyWriter(path, self.fps)
            self.first_file = self.first_file or path
        before = self.writer.frames
        start, end = self.writer.append(source)
        copied = self.writer.frames - before
        if copied != expected_frames:
            raise ExportError(f"{source}: has {copied} video frames, the frame table has {expected_frames} rows")
        return self._columns(start, end)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
