"""A LeRobot v3.0 shard read for training: what a sample needs, decoded on demand, nothing else.

`ShardReader.item(index)` returns what `LeRobotDataset(..., delta_timestamps=...)[index]` returns for
the keys the trainer uses — the same values, the same `*_is_pad` flags and episode clamping, the
same video frames — at a fraction of the CPU cost (`bench/train_data.py`), in memory that does not
grow with the frames a worker indexes (`bench/trainer_index.py`):

- A shard is indexed by per-episode arrays only (frame range, video file and offset) and one entry per
  parquet row group (its range of global frame indices, from the footer's statistics). No frame-table
  column is held: a worker of a 100 M-frame mixture would otherwise hold ≈300 B × 100 M.
- An item decodes its episode's row group(s) — the export writes one per episode — from the memory-
  mapped data file into numpy arrays (the rows of its whole window are in it); a small LRU of decoded
  episodes, of open data files and of open videos is kept per process, shared by all its shards, so
  what a worker holds is bounded whatever the number of shards, episodes or frames.
- Each requested video frame is decoded by seeking to the keyframe before it and decoding forward to
  it (the export's AV1 GOP of 2 makes that one or two frames), instead of every frame between the
  earliest and the latest timestamp of the window (≈43 frames for 4 history frames 16 apart).
  Frames come out as uint8 RGB, converted the way LeRobot's PyAV path converts them
  (`core.video.FrameSeeker`, the only place PyAV is used).

LeRobot's semantics kept (lerobot 0.6.1 `DatasetReader`): delta k/fps → index offset round(k·fps);
query indices clamped into the episode, `{key}_is_pad` True outside it; a video key's frames are
looked up at the clamped rows' timestamps plus the episode's `from_timestamp` in its file; the
nearest decoded frame must lie within `tolerance_s`.
"""

import functools
import itertools
import json
import os
from collections import OrderedDict
from collections.abc import Callable, Hashable
from dataclasses import dataclass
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
OPEN_TABLES = 16  # data files kept open per process, each with its parsed parquet footer …
FOOTER_BYTES = 32 << 20  # … of at most this many bytes in all (≈11 kB per row group, i.e. per episode)
FOOTER_SCALE = 8  # a parsed footer's bytes per serialized byte (measured with pyarrow 26: 2.75 MB for 352 kB)
EPISODES_KEPT = 16  # decoded episodes kept per process …
EPISODE_BYTES = 32 << 20  # … and at most this many bytes of them (one is always kept)
FORWARD_FRAMES = 4  # a frame at most this far ahead of the last decoded one is reached by decoding on
_TOKENS = itertools.count()  # one per reader: its decoded episodes' cache keys (ids can be reused)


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


class _LRU:
    """At most `capacity` values (and `budget` of their sizes, the newest always kept), oldest out first."""

    def __init__(self, capacity: int, budget: int | None = None, close: Callable[[Any], None] | None = None) -> None:
        self.capacity, self.budget, self.close = capacity, budget, close
        self._items: OrderedDict[Hashable, tuple[Any, int]] = OrderedDict()
        self.size = 0

    def get(self, key: Hashable, make: Callable[[], Any], size: Callable[[Any], int] = lambda _: 0) -> Any:
        held = self._items.pop(key, None)
        if held is None:
            value = make()
            held = (value, size(value))
            self.size += held[1]
        self._items[key] = held
        while len(self._items) > self.capacity or (
            self.budget is not None and self.size > self.budget and len(self._items) > 1
        ):
            old, old_size = self._items.popitem(last=False)[1]
            self.size -= old_size
            if self.close is not None:
                self.close(old)
        return held[0]

    def __len__(self) -> int:
        return len(self._items)


class _ProcessCache:
    """What one process keeps across all its shards: every DataLoader worker builds its own (decoders
    and open files are not shared with a fork), bounded whatever the mixture's size."""

    def __init__(self) -> None:
        self.pid = os.getpid()
        self.videos = _LRU(OPEN_VIDEOS, close=lambda v: v.close())
        self.tables = _LRU(OPEN_TABLES, FOOTER_BYTES)
        self.episodes = _LRU(EPISODES_KEPT, EPISODE_BYTES)


_CACHE: _ProcessCache | None = None


def _cache() -> _ProcessCache:
    global _CACHE
    if _CACHE is None or _CACHE.pid != os.getpid():
        _CACHE = _ProcessCache()  # a forked worker starts its own
    return _CACHE


def _parquet(path: Path) -> pq.ParquetFile:
    """A data file, memory-mapped: its pages are the page cache's, not the worker's heap."""
    try:
        return _cache().tables.get(
            path, lambda: pq.ParquetFile(path, memory_map=True), lambda f: FOOTER_SCALE * f.metadata.serialized_size
        )
    except (OSError, pa.ArrowException) as exc:
        raise LoaderError(f"{path}: not a readable parquet file ({exc})") from exc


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


@dataclass(frozen=True)
class _RowGroups:
    """The data files' row groups, one entry each: which file, which group, and the least and greatest
    global frame `index` in it (the footer's statistics), so an episode's rows are found without
    reading any column."""

    files: list[Path]
    file: np.ndarray  # int32 per group
    group: np.ndarray  # int32
    low: np.ndarray  # int64
    high: np.ndarray  # int64
    rows: int
    sorted: bool  # low and high ascending: groups found by bisection

    @classmethod
    def read(cls, files: list[Path], wanted: list[str]) -> "_RowGroups":
        entries: list[tuple[int, int, int, int]] = []
        rows = 0
        for f, path in enumerate(files):
            parquet = _parquet(path)
            missing = [c for c in wanted if c not in parquet.schema_arrow.names]
            if missing:
                raise LoaderError(f"{path}: has no column(s) {', '.join(missing)}")
            meta = parquet.metadata
            rows += meta.num_rows
            entries += [
                (f, g, *_index_range(parquet, g)) for g in range(meta.num_row_groups) if meta.row_group(g).num_rows
            ]
        table = np.array(entries, dtype=np.int64).reshape(-1, 4)
        low, high = table[:, 2].copy(), table[:, 3].copy()
        ascending = bool(np.all(np.diff(low) >= 0) and np.all(np.diff(high) >= 0))
        return cls(files, table[:, 0].astype(np.int32), table[:, 1].astype(np.int32), low, high, rows, ascending)

    def overlapping(self, start: int, end: int) -> list[tuple[Path, int]]:
        """The (file, group) pairs that may hold frames start … end − 1."""
        if self.sorted:
            picked = range(int(np.searchsorted(self.high, start, "left")), int(np.searchsorted(self.low, end, "left")))
        else:
            picked = np.flatnonzero((self.high >= start) & (self.low < end)).tolist()
        return [(self.files[int(self.file[k])], int(self.group[k])) for k in picked]


def _index_range(parquet: pq.ParquetFile, group: int) -> tuple[int, int]:
    """(min, max) of a row group's `index` column: from its statistics, or read where it has none."""
    meta = parquet.metadata.row_group(group)
    for c in range(meta.num_columns):
        column = meta.column(c)
        if column.path_in_schema == "index":
            stats = column.statistics
            if stats is not None and stats.has_min_max:
                return int(stats.min), int(stats.max)
    bounds = pc.min_max(parquet.read_row_group(group, columns=["index"], use_threads=False).column("index"))
    return int(bounds["min"].as_py()), int(bounds["max"].as_py())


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
        self._token = next(_TOKENS)
        self._read_episodes()
        self.wanted = list(dict.fromkeys(["index", "episode_index", "timestamp", "task_index", *columns]))
        files = sorted((self.root / "data").glob("*/*.parquet"))
        if not files:
            raise LoaderError(f"{self.root}: no data/*/*.parquet files")
        self._groups = _RowGroups.read(files, self.wanted)
        tasks = pq.read_table(self.root / "meta" / "tasks.parquet").to_pydict()
        self.tasks = dict(zip(tasks["task_index"], tasks["task"]))

    def _read_episodes(self) -> None:
        """The per-episode arrays an item needs (only these columns: the episodes table also holds
        every feature's statistics per episode)."""
        names = ["episode_index", "dataset_from_index", "dataset_to_index"]
        for key in self.video_keys:
            names += [f"videos/{key}/chunk_index", f"videos/{key}/file_index", f"videos/{key}/from_timestamp"]
        files = sorted((self.root / "meta" / "episodes").glob("*/*.parquet"))
        episodes = pq.ParquetDataset(files).read(columns=names).sort_by("episode_index")
        self._ep_index = _column(episodes, "episode_index").astype(np.int64)
        self._ep_from = _column(episodes, "dataset_from_index").astype(np.int64)
        self._ep_to = _column(episodes, "dataset_to_index").astype(np.int64)
        # episodes in frame order, for the one holding a frame (their own order where it is that)
        self._by_start = None if np.all(np.diff(self._ep_from) >= 0) else np.argsort(self._ep_from, kind="stable")
        self._video_file: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._video_from: dict[str, np.ndarray] = {}
        self._video_paths: dict[tuple[str, int, int], Path] = {}
        for key in self.video_keys:
            chunks = _column(episodes, f"videos/{key}/chunk_index").astype(np.int64)
            files_ = _column(episodes, f"videos/{key}/file_index").astype(np.int64)
            self._video_file[key] = (chunks, files_)
            self._video_from[key] = _column(episodes, f"videos/{key}/from_timestamp").astype(np.float64)
            if len(chunks):
                self._video_path(key, 0)  # a template that is not LeRobot's fails here, not mid-run

    def __len__(self) -> int:
        return self._groups.rows

    def _video_path(self, key: str, episode: int) -> Path:
        chunks, files = self._video_file[key]
        name = (key, int(chunks[episode]), int(files[episode]))
        path = self._video_paths.get(name)
        if path is None:
            if len(self._video_paths) >= 4 * OPEN_VIDEOS:
                self._video_paths.clear()  # a cache of resolved names, not an index: bounded
            path = self._video_paths[name] = video_file(self.root, self.info.get("video_path"), *name)
        return path

    def _episode_of(self, index: int) -> int:
        """The position (in episode order) of the episode holding global frame `index`."""
        starts = self._ep_from if self._by_start is None else self._ep_from[self._by_start]
        k = int(np.searchsorted(starts, index, "right")) - 1
        episode = k if self._by_start is None or k < 0 else int(self._by_start[k])
        if k < 0 or index >= self._ep_to[episode]:
            raise LoaderError(f"{self.root}: frame {index} is in no episode of meta/episodes")
        return episode

    def _episode(self, episode: int) -> dict[str, np.ndarray]:
        """An episode's frame-table columns, its rows in frame order (from the process's LRU)."""
        decode = functools.partial(self._decode, episode)
        return _cache().episodes.get((self._token, episode), decode, lambda c: sum(a.nbytes for a in c.values()))

    def _decode(self, episode: int) -> dict[str, np.ndarray]:
        start, end = int(self._ep_from[episode]), int(self._ep_to[episode])
        parts = [
            _parquet(path).read_row_group(group, columns=self.wanted, use_threads=False)
            for path, group in self._groups.overlapping(start, end)
        ]
        if not parts:
            raise LoaderError(f"{self.root}: no data rows hold frames {start} … {end - 1} of meta/episodes")
        table = pa.concat_tables(parts)
        index = _column(table, "index").astype(np.int64)
        inside = (index >= start) & (index < end)
        if not inside.all():
            table, index = table.filter(pa.array(inside)), index[inside]
        if np.any(np.diff(index) < 0):
            order = np.argsort(index, kind="stable")
            table, index = table.take(pa.array(order)), index[order]
        columns = {name: _column(table, name) for name in self.wanted}
        ep = int(self._ep_index[episode])
        if not np.array_equal(index, np.arange(start, end)) or np.any(columns["episode_index"] != ep):
            raise LoaderError(
                f"{self.root}: the data rows of episode {ep} are not its frames {start} … {end - 1} "
                "(meta/episodes dataset_from_index … dataset_to_index)"
            )
        return columns

    def item(self, index: int) -> dict[str, np.ndarray | str]:
        """What LeRobot's item holds for these keys (numpy instead of torch; frames uint8 `[N, H, W, 3]`,
        or `[H, W, 3]` for a video key without deltas)."""
        index = int(index)
        episode = self._episode_of(index)
        columns = self._episode(episode)
        start, end = int(self._ep_from[episode]), int(self._ep_to[episode])
        row = index - start
        out: dict[str, np.ndarray | str] = {}
        query_rows: dict[str, np.ndarray] = {}
        for key, deltas in self.delta_indices.items():
            wanted = index + np.asarray(deltas, dtype=np.int64)
            out[f"{key}_is_pad"] = (wanted < start) | (wanted >= end)
            query_rows[key] = np.clip(wanted, start, end - 1) - start
        for key, values in columns.items():
            out[key] = values[query_rows[key]] if key in query_rows else values[row]
        videos = _cache().videos
        for key in self.video_keys:
            times = columns["timestamp"][query_rows[key]] if key in query_rows else [columns["timestamp"][row]]
            path = self._video_path(key, episode)
            video = videos.get(path, functools.partial(_Video, path))
            base = float(self._video_from[key][episode])
            frames = np.stack([video.frame_at(base + float(t), self.tolerance_s) for t in times])
            out[key] = frames if key in query_rows else frames[0]
        out["task"] = self.tasks[int(columns["task_index"][row])]
        return out

    def value(self, column: str, index: int) -> Any:
        """One frame-table value at a global frame index (no video decoded)."""
        index = int(index)
        episode = self._episode_of(index)
        return self._episode(episode)[column][index - int(self._ep_from[episode])]

    def episode_bounds(self, episode_index: int) -> tuple[int, int]:
        """(first global frame, length) of an episode."""
        return int(self._ep_from[episode_index]), int(self._ep_to[episode_index] - self._ep_from[episode_index])
