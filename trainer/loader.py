"""A LeRobot v3.0 shard read for training: what a sample needs, decoded once, nothing else.

`ShardReader.item(index)` returns what `LeRobotDataset(..., delta_timestamps=...)[index]` returns for
the keys the trainer uses — the same values, the same `*_is_pad` flags and episode clamping, the
same video frames — at a fraction of the CPU cost (`bench/train_data.py`):

- The frame table's columns are read once per shard into numpy arrays; an item is array indexing,
  not Hugging Face `datasets` row lookups (whose `Features` deep copies cost ≈25 ms per sample).
- Each requested video frame is decoded by seeking to the keyframe before it and decoding forward to
  it (the export's AV1 GOP of 2 makes that one or two frames), instead of every frame between the
  earliest and the latest timestamp of the window (≈43 frames for 4 history frames 16 apart).
  Frames come out as uint8 RGB, converted the way LeRobot's PyAV path converts them
  (`core.video.FrameSeeker`, the only place PyAV is used).
- Containers stay open between items (a small LRU per process), so a worker does not reopen and
  re-probe a file for every sample.

LeRobot's semantics kept (lerobot 0.6.1 `DatasetReader`): delta k/fps → index offset round(k·fps);
query indices clamped into the episode, `{key}_is_pad` True outside it; a video key's frames are
looked up at the clamped rows' timestamps plus the episode's `from_timestamp` in its file; the
nearest decoded frame must lie within `tolerance_s`.
"""

import json
import os
from collections import OrderedDict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from core.errors import ActivescaleError
from core.paths import PathEscapeError, PathTemplateError, template_file
from core.video import FrameSeeker, VideoError

OPEN_VIDEOS = 24  # containers kept open per process (a few episodes × cameras in flight)
FORWARD_FRAMES = 4  # a frame at most this far ahead of the last decoded one is reached by decoding on


class LoaderError(ActivescaleError, RuntimeError):
    """A shard the fast loader cannot read, or a frame it cannot find within tolerance."""


class _Video:
    """One open mp4 (`core.video.FrameSeeker`), its errors as `LoaderError`."""

    def __init__(self, path: Path) -> None:
        try:
            self.seeker = FrameSeeker(path, FORWARD_FRAMES)
        except VideoError as exc:
            raise LoaderError(str(exc)) from exc

    def close(self) -> None:
        self.seeker.close()

    def frame_at(self, ts: float, tolerance_s: float) -> np.ndarray:
        try:
            return self.seeker.frame_at(ts, tolerance_s)
        except VideoError as exc:
            raise LoaderError(str(exc)) from exc


class _Videos:
    """An LRU of open videos (per process: every DataLoader worker builds its own)."""

    def __init__(self, capacity: int = OPEN_VIDEOS) -> None:
        self.capacity = capacity
        self.pid = os.getpid()
        self._open: OrderedDict[Path, _Video] = OrderedDict()

    def get(self, path: Path) -> _Video:
        video = self._open.pop(path, None)
        if video is None:
            video = _Video(path)
            while len(self._open) >= self.capacity:
                self._open.popitem(last=False)[1].close()
        self._open[path] = video
        return video


def _column(table: pa.Table, name: str) -> np.ndarray:
    """A frame-table column as a numpy array: fixed-size lists become `[N, D]`."""
    col = table.column(name).combine_chunks()
    if pa.types.is_fixed_size_list(col.type) or pa.types.is_list(col.type):
        n = len(col)
        flat = pc.list_flatten(col).to_numpy(zero_copy_only=False)
        return flat.reshape(n, -1) if n else flat.reshape(0, 0)
    return col.to_numpy(zero_copy_only=False)


def video_file(root: Path, template: object, key: str, chunk: int, file: int) -> Path:
    """A shard's video file from info.json's `video_path`: only LeRobot's named fields with small
    integer formats (`core.paths.format_path_template`), the result confined to the shard folder."""
    what = f"{root / 'meta' / 'info.json'} video_path"
    if not isinstance(template, str):
        raise LoaderError(f"{what}: {template!r} is not a LeRobot video template")
    try:
        return template_file(root, template, what, video_key=key, chunk_index=chunk, file_index=file)
    except (PathTemplateError, PathEscapeError) as exc:
        raise LoaderError(str(exc)) from exc


class ShardReader:
    """One LeRobot v3.0 dataset folder, for items with `delta_timestamps` (seconds per key)."""

    def __init__(
        self,
        root: str | Path,
        delta_timestamps: dict[str, list[float]],
        columns: list[str],
        video_keys: list[str],
        tolerance_s: float = 1e-4,
    ) -> None:
        self.root = Path(root)
        try:
            self.info = json.loads((self.root / "meta" / "info.json").read_text())
        except (OSError, ValueError) as exc:
            raise LoaderError(f"{self.root}: no readable meta/info.json ({exc})") from exc
        self.fps = float(self.info["fps"])
        self.tolerance_s = tolerance_s
        self.video_keys = list(video_keys)
        self.delta_indices = {k: [round(d * self.fps) for d in v] for k, v in delta_timestamps.items()}
        episodes = pq.ParquetDataset(sorted((self.root / "meta" / "episodes").glob("*/*.parquet"))).read()
        episodes = episodes.sort_by("episode_index")
        self._ep_from = _column(episodes, "dataset_from_index").astype(np.int64)
        self._ep_to = _column(episodes, "dataset_to_index").astype(np.int64)
        self._video_file = {}
        self._video_from = {}
        for key in self.video_keys:
            chunks = _column(episodes, f"videos/{key}/chunk_index")
            files = _column(episodes, f"videos/{key}/file_index")
            self._video_file[key] = [
                video_file(self.root, self.info.get("video_path"), key, int(c), int(f)) for c, f in zip(chunks, files)
            ]
            self._video_from[key] = _column(episodes, f"videos/{key}/from_timestamp").astype(np.float64)
        wanted = list(dict.fromkeys(["index", "episode_index", "timestamp", "task_index", *columns]))
        files = sorted((self.root / "data").glob("*/*.parquet"))
        if not files:
            raise LoaderError(f"{self.root}: no data/*/*.parquet files")
        table = pa.concat_tables(pq.read_table(f, columns=wanted) for f in files)
        self.columns = {name: _column(table, name) for name in wanted}
        index = self.columns["index"].astype(np.int64)
        self._row_of = (
            None if np.array_equal(index, np.arange(len(index))) else {int(i): r for r, i in enumerate(index)}
        )
        tasks = pq.read_table(self.root / "meta" / "tasks.parquet").to_pydict()
        self.tasks = dict(zip(tasks["task_index"], tasks["task"]))
        self._videos = None

    def __len__(self) -> int:
        return len(self.columns["index"])

    def _rows(self, indices: Iterable[int] | np.ndarray) -> np.ndarray:
        idx = np.asarray(indices, dtype=np.int64)
        return idx if self._row_of is None else np.array([self._row_of[int(i)] for i in idx], dtype=np.int64)

    def item(self, index: int) -> dict[str, np.ndarray | str]:
        """What LeRobot's item holds for these keys (numpy instead of torch; frames uint8 `[N, H, W, 3]`,
        or `[H, W, 3]` for a video key without deltas)."""
        row = int(self._rows([index])[0])
        ep = int(self.columns["episode_index"][row])
        start, end = int(self._ep_from[ep]), int(self._ep_to[ep])
        out: dict[str, np.ndarray | str] = {}
        query_rows: dict[str, np.ndarray] = {}
        for key, deltas in self.delta_indices.items():
            wanted = index + np.asarray(deltas, dtype=np.int64)
            out[f"{key}_is_pad"] = (wanted < start) | (wanted >= end)
            query_rows[key] = self._rows(np.clip(wanted, start, end - 1))
        for key, values in self.columns.items():
            out[key] = values[query_rows[key]] if key in query_rows else values[row]
        if self._videos is None or self._videos.pid != os.getpid():
            self._videos = _Videos()  # a forked DataLoader worker opens its own: decoders are not shared
        for key in self.video_keys:
            times = (
                self.columns["timestamp"][query_rows[key]] if key in query_rows else [self.columns["timestamp"][row]]
            )
            video = self._videos.get(self._video_file[key][ep])
            base = float(self._video_from[key][ep])
            frames = np.stack([video.frame_at(base + float(t), self.tolerance_s) for t in times])
            out[key] = frames if key in query_rows else frames[0]
        out["task"] = self.tasks[int(self.columns["task_index"][row])]
        return out

    def value(self, column: str, index: int) -> Any:
        """One frame-table value at a global frame index (no video decoded)."""
        return self.columns[column][int(self._rows([index])[0])]

    def episode_bounds(self, episode_index: int) -> tuple[int, int]:
        """(first global frame, length) of an episode."""
        return int(self._ep_from[episode_index]), int(self._ep_to[episode_index] - self._ep_from[episode_index])
