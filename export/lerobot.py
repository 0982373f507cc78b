"""`export lerobot`: workspace → `export/<name>/` with a mixture manifest and LeRobot v3.0 shards.

Written with pyarrow and PyAV directly (ARCHITECTURE.md §5): frame tables become `data/` parquet,
workspace mp4s are stream-copied into `videos/` (no decode, no encode), and `meta/` is written to
the v3.0 layout that `lerobot.datasets.LeRobotDataset` reads. A shard is built in a hidden folder
beside its final place and renamed into it when complete.
"""

import json
import os
import shutil
import tempfile
import uuid
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from activescale import __version__
from activescale.workspace import Workspace, atomic_write_text
from export.stats import image_stats, vector_stats
from export.video import CODECS, StreamCopyWriter, StreamEncoder, VideoError, codec_by_name, probe
from transforms.balance import mixture_weights
from transforms.normalize import MaskedStats
from transforms.window import WindowSpec, gather_windows

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_SIZE_MB = 100
VIDEO_FILE_SIZE_MB = 200
DEFAULT_SHARD_FRAMES = 200_000
IMAGE_STAT_SAMPLES = 6  # frames decoded per episode and camera for image stats (the only decoding export does)
IMAGE_STAT_WIDTH = 160
WINDOW = WindowSpec()  # history −48, −32, −16, 0 and a 50-step action chunk (ARCHITECTURE.md §4)
EMBODIMENT_GROUP = {"robot": "robot", "human": "human"}


class ExportError(RuntimeError):
    """The workspace cannot be exported (missing frames or media, inconsistent episodes)."""


def video_key(role: str) -> str:
    return f"observation.images.{role}"


def _feature(dtype: str, shape: tuple[int, ...], names) -> dict:
    return {"dtype": dtype, "shape": list(shape), "names": names}


VECTOR_FEATURES = {
    "observation.state": ("state", _feature("float32", (schemas.STATE_DIM,), list(schemas.STATE_NAMES))),
    "observation.state_mask": ("state_mask", _feature("bool", (schemas.STATE_DIM,), list(schemas.STATE_NAMES))),
    "action": ("action", _feature("float32", (schemas.STATE_DIM,), list(schemas.STATE_NAMES))),
    "action_mask": ("action_mask", _feature("bool", (schemas.STATE_DIM,), list(schemas.STATE_NAMES))),
    "observation.camera_pose": ("camera_pose", _feature("float32", (schemas.CAMERA_POSE_DIM,), list(schemas.CAMERA_POSE_NAMES))),
    "observation.camera_pose_valid": ("camera_pose_valid", _feature("bool", (1,), None)),
    "observation.base_velocity": ("base_velocity", _feature("float32", (2,), list(schemas.BASE_VELOCITY_NAMES))),
    "observation.base_velocity_valid": ("base_velocity_valid", _feature("bool", (1,), None)),
    "subtask_index": ("subtask_index", _feature("int64", (1,), None)),
}
# What masks which feature in the statistics.
STAT_MASKS = {
    "observation.state": "observation.state_mask",
    "action": "action_mask",
    "observation.camera_pose": "observation.camera_pose_valid",
    "observation.base_velocity": "observation.base_velocity_valid",
}
DEFAULT_FEATURES = {
    "timestamp": _feature("float32", (1,), None),
    "frame_index": _feature("int64", (1,), None),
    "episode_index": _feature("int64", (1,), None),
    "index": _feature("int64", (1,), None),
    "task_index": _feature("int64", (1,), None),
}


@dataclass
class ShardPlan:
    source: str
    name: str
    group: str
    episodes: list[dict]

    @property
    def frames(self) -> int:
        return sum(e["frame_count"] for e in self.episodes)


@dataclass
class ExportSummary:
    root: Path
    shards: list[dict] = field(default_factory=list)

    def report(self) -> str:
        lines = [f"exported {len(self.shards)} shard(s) to {self.root}"]
        for s in self.shards:
            kept = " (unchanged, kept)" if s.get("kept") else ""
            lines.append(f"  {s['name']}: {s['source']} ({s['group']}), {s['episodes']} episodes, {s['frames']} frames, cameras {', '.join(s['cameras'])}{kept}")
        return "\n".join(lines)


def plan_shards(episodes: list[dict], shard_frames: int) -> list[ShardPlan]:
    """Whole episodes per shard, per source, in episode-id order; a new shard when the next overflows."""
    plans: list[ShardPlan] = []
    by_source: dict[str, list[dict]] = {}
    for ep in sorted(episodes, key=lambda e: (e["episode_id"], (e.get("_clip") or (0, 0))[0])):
        by_source.setdefault(ep["source"], []).append(ep)
    for source, eps in sorted(by_source.items()):
        current: list[dict] = []
        frames = 0
        for ep in eps:
            length = ep.get("_frames", ep["frame_count"])
            if current and frames + length > shard_frames:
                plans.append(ShardPlan(source, "", EMBODIMENT_GROUP[current[0]["embodiment"]], current))
                current, frames = [], 0
            current.append(ep)
            frames += length
        if current:
            plans.append(ShardPlan(source, "", EMBODIMENT_GROUP[current[0]["embodiment"]], current))
    counters: dict[str, int] = {}
    for plan in plans:
        plan.name = f"{plan.source}-{counters.get(plan.source, 0):04d}"
        counters[plan.source] = counters.get(plan.source, 0) + 1
    return plans


def _column(table: pa.Table, name: str, width: int | None) -> np.ndarray:
    col = table.column(name).combine_chunks()
    if width is None:
        return col.to_numpy(zero_copy_only=False)
    return col.values.to_numpy(zero_copy_only=False).reshape(-1, width)


def _cameras_of(plan: ShardPlan) -> list[str]:
    """Camera roles every episode of the shard has (LeRobot needs the same features in every episode)."""
    roles = None
    for ep in plan.episodes:
        have = {c["role"] for c in ep["cameras"]}
        roles = have if roles is None else roles & have
    return [r for r in schemas.CAMERA_ROLES if r in (roles or set())]


def _sample_frames(path: Path, frame_indices: np.ndarray, fps: int) -> list[np.ndarray]:
    """A few frames (downsampled) for image statistics: the keyframe at or before each index.

    Taking the keyframe the seek lands on, rather than decoding forward to the exact index, makes one
    decode per sample whatever the source's GOP; which frames are sampled does not matter for stats.
    """
    out = []
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        tb = stream.time_base
        for k in frame_indices:
            container.seek(int(float(k) / fps / tb), stream=stream, backward=True, any_frame=False)
            frame = next(container.decode(stream), None)
            if frame is not None:
                h = max(1, round(frame.height * IMAGE_STAT_WIDTH / frame.width))
                out.append(frame.to_ndarray(format="rgb24", width=IMAGE_STAT_WIDTH, height=h))
    return out


def _fits_as_is(source: Path, fps: int, frames: int) -> bool:
    """True when the mp4 can be placed as it is: exactly `frames` packets at k/fps from 0 (so
    LeRobot's from_timestamp = 0 addresses frame k at k/fps). A demux, no decode."""
    with av.open(str(source)) as container:
        stream = container.streams.video[0]
        ticks = Fraction(stream.time_base) * fps
        pts = sorted(p.pts for p in container.demux(stream) if p.size and p.pts is not None)
    if len(pts) != frames:
        return False
    expected = [round(k / ticks) for k in range(frames)]  # frame k's pts in the stream's time base
    return all(abs(a - b) <= 1 for a, b in zip(pts, expected))


class _VideoFiles:
    """One camera's `videos/<key>/chunk-XXX/file-YYY.mp4` sequence.

    Default: one file per episode, hard-linked (or copied) from the workspace when it already fits —
    the layout LeRobot's own aggregation writes with `concatenate_videos=False`; nothing is re-muxed.
    `concat=True`: episodes are re-muxed into files rolled over by size (LeRobot's default layout,
    fewer files for the Hub).
    """

    def __init__(self, root: Path, key: str, fps: int, concat: bool = False) -> None:
        self.root, self.key, self.fps, self.concat = root, key, fps, concat
        self.chunk, self.file = 0, 0
        self.writer: StreamCopyWriter | None = None
        self.first_file: Path | None = None
        self.used = False

    def _path(self) -> Path:
        return self.root / "videos" / self.key / f"chunk-{self.chunk:03d}" / f"file-{self.file:03d}.mp4"

    def _next_file(self) -> None:
        self.file += 1
        if self.file >= CHUNKS_SIZE:
            self.chunk, self.file = self.chunk + 1, 0

    def append(self, source: Path, expected_frames: int) -> dict:
        if not self.concat:
            return self._place(source, expected_frames)
        return self._append_concat(source, expected_frames)

    def _place(self, source: Path, expected_frames: int) -> dict:
        if self.used:
            self._next_file()
        self.used = True
        path = self._path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.first_file = self.first_file or path
        if _fits_as_is(source, self.fps, expected_frames):
            try:
                os.link(source, path)
            except OSError:  # another filesystem: a plain byte copy
                shutil.copyfile(source, path)
        else:  # timestamps not at k/fps from 0: re-mux (packets still copied, not re-encoded)
            writer = StreamCopyWriter(path, self.fps)
            try:
                writer.append(source)
            finally:
                writer.close()
            if writer.frames != expected_frames:
                raise ExportError(f"{source}: has {writer.frames} video frames, the frame table has {expected_frames} rows")
        return {
            f"videos/{self.key}/chunk_index": self.chunk,
            f"videos/{self.key}/file_index": self.file,
            f"videos/{self.key}/from_timestamp": 0.0,
            f"videos/{self.key}/to_timestamp": expected_frames / self.fps,
        }

    def _append_concat(self, source: Path, expected_frames: int) -> dict:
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
        return {
            f"videos/{self.key}/chunk_index": self.chunk,
            f"videos/{self.key}/file_index": self.file,
            f"videos/{self.key}/from_timestamp": start,
            f"videos/{self.key}/to_timestamp": end,
        }

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def _episode_table(ws: Workspace, ep: dict, fps: int, columns: list[str] | None = None) -> tuple[pa.Table, int, int, int]:
    """The rows of one exported episode: its clip, every `step`-th frame for a lower `fps`.

    Returns (table, clip start, clip end, step); the table's frame_index is the source's.
    """
    table = pq.read_table(ws.path(ep["frames_path"]), columns=columns)
    total = table.num_rows
    if total != ep["frame_count"]:
        raise ExportError(f"{ep['episode_id']}: frame table has {total} rows, catalog says {ep['frame_count']}")
    start, end = ep.get("_clip") or (0, total)
    if not 0 <= start < end <= total:
        raise ExportError(f"{ep['episode_id']}: clip [{start}, {end}) is outside its {total} frames")
    if ep["fps"] % fps:
        raise ExportError(f"{ep['episode_id']}: recorded at {ep['fps']} fps, which {fps} fps does not divide (frames are selected, not invented)")
    step = ep["fps"] // fps
    table = table.slice(start, end - start)
    if step > 1:
        table = table.take(pa.array(np.arange(0, end - start, step)))
    return table, start, end, step


def _next_frame_actions(action: np.ndarray, action_mask: np.ndarray, state: np.ndarray, state_mask: np.ndarray, dims: list[int]):
    """Recompute the "state at the next frame" action dims on the kept frames (after an fps change)."""
    if not dims:
        return action, action_mask
    action, action_mask = action.copy(), action_mask.copy()
    nxt = np.concatenate([np.arange(1, len(state)), [len(state) - 1]])
    action[:, dims] = state[nxt][:, dims]
    action_mask[:, dims] = state_mask[nxt][:, dims]
    return action, action_mask


def _write_indexed_table(mapping: dict[str, int], index_name: str, column: str, path: Path) -> None:
    """A parquet file that pandas reads back as a DataFrame indexed by the text (what LeRobot reads
    tasks.parquet as), written with pyarrow and pandas' own schema metadata, so pandas need not be imported."""
    pandas_meta = {
        "index_columns": [index_name],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object", "metadata": {"encoding": "UTF-8"}}],
        "columns": [
            {"name": column, "field_name": column, "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
            {"name": index_name, "field_name": index_name, "pandas_type": "unicode", "numpy_type": "object", "metadata": None},
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.0.0",
    }
    schema = pa.schema([(column, pa.int64()), (index_name, pa.string())], metadata={b"pandas": json.dumps(pandas_meta).encode()})
    table = pa.table({column: list(mapping.values()), index_name: list(mapping.keys())}, schema=schema)
    pq.write_table(table, path)


def _reencode(source: Path, start: int, end: int, size: tuple[int, int], fps: int, codec: str, out: Path, step: int = 1) -> Path:
    """Frames start, start + step, … < end of `source`, resized to `size` (H, W), encoded once into `out`.

    Frames are counted in decode order (the workspace's mp4s hold exactly one frame per row), so the
    result has exactly end − start frames or this raises.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    height, width = size
    encoder = StreamEncoder(out, width, height, fps, codec_by_name(codec if codec in CODECS else "av1"))
    try:
        with av.open(str(source)) as container:
            for k, frame in enumerate(container.decode(video=0)):
                if k >= end:
                    break
                if k >= start and (k - start) % step == 0:
                    encoder.write(frame.to_ndarray(format="rgb24", width=width, height=height))
        written = encoder.close()
    except BaseException:
        encoder.abort()
        raise
    if written != len(range(start, end, step)):
        raise ExportError(f"{source}: has too few frames for the clip [{start}, {end}) (wrote {written})")
    return out


def _write_shard(
    ws: Workspace,
    plan: ShardPlan,
    dest: Path,
    stats_stride: int = 1,
    resize: tuple[int, int] | None = None,
    fps: int | None = None,
    concat_videos: bool = False,
) -> dict:
    scratch = dest.parent / "reencoded"  # inside the shard's hidden temporary folder
    fps = fps or _shard_fps(plan)
    roles = _cameras_of(plan)
    tasks: dict[str, int] = {}
    for ep in plan.episodes:
        tasks.setdefault(ep["task"] or "", len(tasks))
    subtasks: dict[str, int] = {}  # shard-wide subtask text -> index (meta/subtasks.parquet)
    for ep in plan.episodes:
        for span in ep["subtasks"] or []:
            subtasks.setdefault(span["text"], len(subtasks))

    data_path = dest / "data" / "chunk-000" / "file-000.parquet"
    data_path.parent.mkdir(parents=True)
    videos = {role: _VideoFiles(dest, video_key(role), fps, concat_videos) for role in roles}
    episode_rows = []
    collected: dict[str, list[np.ndarray]] = {k: [] for k in [*VECTOR_FEATURES, *DEFAULT_FEATURES]}
    image_samples: dict[str, list[np.ndarray]] = {role: [] for role in roles}
    camera_shapes: dict[str, tuple[int, int]] = {}
    writer = None
    index = 0
    try:
        for episode_index, ep in enumerate(plan.episodes):
            frames, clip_start, clip_end, step = _episode_table(ws, ep, fps)  # a clip is its own episode
            if not np.array_equal(_column(frames, "frame_index", None), np.arange(clip_start, clip_end, step)):
                raise ExportError(f"{ep['episode_id']}: frame_index is not consecutive from 0")
            n = frames.num_rows
            frame_index = np.arange(n, dtype=np.int64)
            cols = {}
            for key, (src, feat) in VECTOR_FEATURES.items():
                width = feat["shape"][0] if feat["shape"] != [1] else None
                arr = _column(frames, src, width)
                dtype = np.dtype(feat["dtype"])
                cols[key] = arr.astype(dtype)
            cols["action"], cols["action_mask"] = _next_frame_actions(
                cols["action"], cols["action_mask"], cols["observation.state"], cols["observation.state_mask"],
                (ep.get("action_next_frame_dims") or []) if step > 1 else [],
            )
            cols["timestamp"] = (frame_index / fps).astype(np.float32)
            cols["frame_index"] = frame_index
            cols["episode_index"] = np.full(n, episode_index, dtype=np.int64)
            cols["index"] = np.arange(index, index + n, dtype=np.int64)
            cols["task_index"] = np.full(n, tasks[ep["task"] or ""], dtype=np.int64)
            # Frame tables index the episode's own span list; the shard indexes its subtask table.
            local = cols["subtask_index"].astype(np.int64)
            to_shard = np.array([subtasks[span["text"]] for span in ep["subtasks"] or []] + [-1], dtype=np.int64)
            if local.max(initial=-1) >= len(to_shard) - 1:
                raise ExportError(f"{ep['episode_id']}: subtask_index {local.max()} but the episode has {len(to_shard) - 1} subtasks")
            cols["subtask_index"] = to_shard[local]  # -1 maps to the trailing -1
            arrays = {}
            for key, arr in cols.items():
                if arr.ndim == 2:
                    arrays[key] = pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
                else:
                    arrays[key] = pa.array(arr)
            table = pa.table(arrays)
            if writer is None:
                writer = pq.ParquetWriter(data_path, table.schema, compression="snappy")
            writer.write_table(table)  # one row group per episode, as LeRobot writes it
            for key, arr in cols.items():
                collected[key].append(arr)

            row = {
                "episode_index": episode_index,
                "tasks": [ep["task"] or ""],
                "length": n,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": index,
                "dataset_to_index": index + n,
            }
            cams = {c["role"]: c for c in ep["cameras"]}
            for role in roles:
                media = ws.path(cams[role]["media_path"])
                if not media.exists():
                    raise ExportError(f"{ep['episode_id']}: media file missing: {media}")
                shape = resize or (cams[role]["height"], cams[role]["width"])
                if camera_shapes.setdefault(role, shape) != shape:
                    raise ExportError(f"{ep['episode_id']}: {role} is {shape}, other episodes are {camera_shapes[role]}")
                whole = (clip_start, clip_end) == (0, ep["frame_count"]) and step == 1
                if not whole or shape != (cams[role]["height"], cams[role]["width"]):
                    # a clip, a new size or a lower fps: the one re-encode, of just the frames kept
                    out = scratch / f"{episode_index}-{role}.mp4"
                    media = _reencode(media, clip_start, clip_end, shape, fps, cams[role]["codec"], out, step)
                row.update(videos[role].append(media, n))
                picks = np.unique(np.linspace(0, n - 1, min(n, IMAGE_STAT_SAMPLES)).round().astype(int))
                image_samples[role].extend(_sample_frames(media, picks, fps))
            row["meta/episodes/chunk_index"] = 0
            row["meta/episodes/file_index"] = 0
            episode_rows.append(row)
            index += n
    finally:
        if writer is not None:
            writer.close()
        for v in videos.values():
            v.close()

    # meta/
    meta = dest / "meta"
    (meta / "episodes" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.Table.from_pylist(episode_rows), meta / "episodes" / "chunk-000" / "file-000.parquet")
    _write_indexed_table(tasks, "task", "task_index", meta / "tasks.parquet")
    _write_indexed_table(subtasks, "subtask", "subtask_index", meta / "subtasks.parquet")
    features = {key: feat for key, (_, feat) in VECTOR_FEATURES.items()}
    for role in roles:
        info = probe(videos[role].first_file)
        h, w = camera_shapes[role]
        codec = next(c["codec"] for c in plan.episodes[0]["cameras"] if c["role"] == role)
        features[video_key(role)] = {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": info.codec or codec,
                "video.pix_fmt": info.pix_fmt,
                "video.fps": fps,
                "video.channels": 3,
                "has_audio": False,
                "is_depth_map": False,
            },
        }
    features.update(DEFAULT_FEATURES)
    info_json = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": plan.episodes[0]["robot_type"],
        "fps": fps,
        "features": features,
        "total_episodes": len(plan.episodes),
        "total_frames": index,
        "total_tasks": len(tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_MB,
        "video_files_size_in_mb": VIDEO_FILE_SIZE_MB,
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4" if roles else None,
        "splits": {"train": f"0:{len(plan.episodes)}"},
    }
    (meta / "info.json").write_text(json.dumps(info_json, indent=4))

    merged = {k: np.concatenate(v) for k, v in collected.items()}
    stats = {}
    for key, arr in merged.items():
        mask_key = STAT_MASKS.get(key)
        mask = None
        if mask_key:
            mask = merged[mask_key]
            if mask.ndim == 1 and arr.ndim == 2:
                mask = np.repeat(mask[:, None], arr.shape[1], axis=1)
        stats[key] = vector_stats(arr.astype(np.float64), mask)
    for role, samples in image_samples.items():
        stats[video_key(role)] = image_stats(samples)
    (meta / "stats.json").write_text(json.dumps(stats, indent=4))

    return {
        "name": plan.name,
        "path": plan.name,
        "source": plan.source,
        "group": plan.group,
        "robot_type": plan.episodes[0]["robot_type"],
        "episodes": len(plan.episodes),
        "frames": index,
        "fps": fps,
        "cameras": [video_key(r) for r in roles],
        "episode_ids": [e["episode_id"] for e in plan.episodes],
        "clips": [list(e.get("_clip") or (0, e["frame_count"])) for e in plan.episodes],  # [start, end) frames
    }


def _shard_fps(plan: ShardPlan) -> int:
    fps_values = {e["fps"] for e in plan.episodes}
    if len(fps_values) != 1:
        raise ExportError(f"shard {plan.name}: episodes have different fps {sorted(fps_values)} (pass --fps to convert)")
    return fps_values.pop()


def _window_stats(ws: Workspace, plan: ShardPlan, stride: int = 1, fps: int | None = None) -> tuple[MaskedStats, MaskedStats]:
    """State and action statistics of the shard's training windows (human: re-anchored).

    Read from the workspace frame tables (vectors only, no video), so a resumed export recomputes them
    cheaply for shards it keeps.
    """
    state, action = MaskedStats(schemas.STATE_DIM), MaskedStats(schemas.STATE_DIM)
    fps = fps or _shard_fps(plan)
    for ep in plan.episodes:
        names = ["state", "state_mask", "action", "action_mask", "camera_pose", "camera_pose_valid"]
        table, _, _, step = _episode_table(ws, ep, fps, names)
        widths = {"state": 23, "state_mask": 23, "action": 23, "action_mask": 23, "camera_pose": 9, "camera_pose_valid": None}
        cols = {name: _column(table, name, widths[name]) for name in names}
        dims = (ep.get("action_next_frame_dims") or []) if step > 1 else []
        cols["action"], cols["action_mask"] = _next_frame_actions(cols["action"], cols["action_mask"], cols["state"], cols["state_mask"], dims)
        windows = gather_windows(
            cols["state"], cols["state_mask"], cols["action"], cols["action_mask"], cols["camera_pose"], cols["camera_pose_valid"],
            WINDOW,
            reanchor=ep["embodiment"] == "human",  # human poses are re-expressed per window; robots stay put
            starts=np.arange(0, table.num_rows, stride),
        )
        state.add(windows.state, windows.state_mask)
        action.add(windows.action, windows.action_mask)
    return state, action


def _signature(plan: ShardPlan, resize, fps, concat_videos) -> str:
    """What a shard was made from; an existing shard with the same signature is kept on a rerun."""
    import hashlib

    parts = {
        "exporter": __version__,
        "resize": list(resize) if resize else None,
        "fps": fps,
        "concat_videos": concat_videos,
        "episodes": [[e["episode_id"], e["content_hash"], list(e.get("_clip") or (0, e["frame_count"]))] for e in plan.episodes],
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


SHARD_RECORD = "meta/activescale_shard.json"  # our own note beside LeRobot's meta files


def _normalization(shards: list[dict]) -> dict:
    """Per-source state and action statistics over training windows (human: re-anchored), masked
    values excluded, exact over every window of every shard of the source (merged, not averaged)."""
    out = {}
    for source in sorted({s["source"] for s in shards}):
        state, action = MaskedStats(schemas.STATE_DIM), MaskedStats(schemas.STATE_DIM)
        for s in shards:
            if s["source"] == source:
                state.merge(s["_window_stats"][0])
                action.merge(s["_window_stats"][1])
        out[source] = {"state": state.result(), "action": action.result()}
    return out


def _selected(ws: Workspace, name: str, episodes: list[dict]) -> list[dict]:
    """The catalog rows a selection names, one per clip (`_clip` = [start, end) frames)."""
    path = ws.root / "selections" / f"{name}.parquet"
    if not path.exists():
        have = sorted(p.stem for p in (ws.root / "selections").glob("*.parquet")) if (ws.root / "selections").exists() else []
        raise ExportError(f"{path}: no selection named {name!r} (have {have or 'none'}; run `activescale curate` first)")
    rows = pq.read_table(path).to_pylist()
    by_id = {e["episode_id"]: e for e in episodes}
    out = []
    for r in rows:
        ep = by_id.get(r["episode_id"])
        if ep is None:
            raise ExportError(f"{path}: selects {r['episode_id']!r}, which is not in the workspace catalog")
        start = r.get("clip_start") or 0
        end = r.get("clip_end") if r.get("clip_end") is not None else ep["frame_count"]
        out.append({**ep, "_clip": (int(start), int(end)), "_frames": int(end) - int(start), "_priority": r.get("priority")})
    if not out:
        raise ExportError(f"{path}: the selection is empty")
    return out


def export_lerobot(
    workspace: Workspace,
    out: Path,
    name: str,
    *,
    shard_frames: int = DEFAULT_SHARD_FRAMES,
    progress: bool = True,
    selection: str | None = None,
    resize: tuple[int, int] | None = None,
    fps: int | None = None,
    concat_videos: bool = False,
) -> ExportSummary:
    """Write `out/name/` from the workspace (or from `selections/<selection>.parquet` of it)."""
    from tqdm import tqdm

    episodes = workspace.episodes().to_pylist()
    if not episodes:
        raise ExportError(f"{workspace.episodes_path}: no episodes to export (run `activescale ingest` first)")
    if selection is not None:
        episodes = _selected(workspace, selection, episodes)
    root = Path(out) / name
    root.mkdir(parents=True, exist_ok=True)
    plans = plan_shards(episodes, shard_frames)
    shards = []
    for plan in tqdm(plans, desc="export lerobot", unit="shard", disable=not progress):
        final = root / plan.name
        signature = _signature(plan, resize, fps, concat_videos)
        record = final / SHARD_RECORD
        kept = None
        if record.exists() and (final / "meta" / "info.json").exists():
            try:
                stored = json.loads(record.read_text())
                kept = stored["shard"] if stored.get("signature") == signature else None
            except (ValueError, KeyError):
                kept = None
        if kept is not None:  # a rerun resumes: this shard is already exactly what would be written
            shard = kept
        else:
            tmp = Path(tempfile.mkdtemp(prefix=f".{plan.name}.", suffix=".tmp", dir=root))
            try:
                shard = _write_shard(workspace, plan, tmp / "shard", resize=resize, fps=fps, concat_videos=concat_videos)
                atomic_write_text(json.dumps({"signature": signature, "shard": shard}, indent=1), tmp / "shard" / SHARD_RECORD)
            except (VideoError, OSError, pa.ArrowException) as exc:
                shutil.rmtree(tmp, ignore_errors=True)
                raise ExportError(f"shard {plan.name}: {exc}") from exc
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
            old = None
            if final.exists():  # swap: the old shard stays whole until the new one is in place
                old = root / f".{plan.name}.{uuid.uuid4().hex}.old"
                final.rename(old)
            (tmp / "shard").rename(final)
            shutil.rmtree(tmp, ignore_errors=True)
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        shard = dict(shard)
        if selection is not None:  # curate's priority per clip, aligned with "clips": a sampling weight for a trainer
            shard["clip_priority"] = [e.get("_priority") for e in plan.episodes]
        shard["_kept"] = kept is not None
        shard["_window_stats"] = _window_stats(workspace, plan, fps=fps)
        shards.append(shard)
    # Shards of an earlier export that this one no longer has would mislead a reader of the folder.
    names = {s["name"] for s in shards}
    for stale in root.iterdir():
        if stale.is_dir() and not stale.name.startswith(".") and stale.name not in names and (stale / "meta" / "info.json").exists():
            shutil.rmtree(stale)
    for shard, weight in zip(shards, mixture_weights(shards)):
        shard["weight"] = float(weight)
    manifest = {
        "format": "activescale-mixture/1",
        "exporter": f"activescale {__version__}",
        "window": {
            "history_offsets": list(WINDOW.history_offsets),
            "history_camera": video_key("front"),
            "chunk_length": WINDOW.chunk_length,
            "reanchor_groups": ["human"],  # poses re-expressed in the anchor camera frame per window
            "anchor": "earliest history frame inside the episode with a valid camera pose",
        },
        "vector_layout": {
            "state_names": list(schemas.STATE_NAMES),
            "camera_pose_names": list(schemas.CAMERA_POSE_NAMES),
            "base_velocity_names": list(schemas.BASE_VELOCITY_NAMES),
        },
        "group_weights": {g: 1.0 / len({s["group"] for s in shards}) for g in sorted({s["group"] for s in shards})},
        "normalization": _normalization(shards),
        "shards": [{k: v for k, v in s.items() if not k.startswith("_")} for s in shards],
    }
    atomic_write_text(json.dumps(manifest, indent=2), root / "mixture.json")
    return ExportSummary(root=root, shards=[{**m, "kept": s["_kept"]} for m, s in zip(manifest["shards"], shards)])
