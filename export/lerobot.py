"""`export lerobot`: workspace → `export/<name>/` with a mixture manifest and LeRobot v3.0 shards.

Written with pyarrow and PyAV directly (ARCHITECTURE.md §5): frame tables become `data/` parquet,
workspace mp4s are stream-copied into `videos/` (no decode, no encode), and `meta/` is written to
the v3.0 layout that `lerobot.datasets.LeRobotDataset` reads.

Two steps, so any executor can run the first (ARCHITECTURE.md §6); `plan_export` plans them and the
app runs the episodes between (`activescale.pipeline.export_lerobot`):
  1. `export_episode` — a plain function of one episode: its rows for the shard, the re-encode it
     needs (a clip, `--resize`, `--fps`; nothing otherwise), its image histograms and its training
     window values for the statistics. It writes a *piece* under `<out>/<name>/.pieces/`, whole or
     not at all, so a killed export rerun redoes only the episodes without one.
  2. `_assemble_shard` — a single writer per shard merges the pieces in episode order: global
     indices, video files (hard-linked when they already fit, re-muxed otherwise), exact statistics.
     The shard is built in a hidden folder beside its final place and renamed into it when complete.
"""

import hashlib
import json
import re
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import av
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import schemas
from core import __version__
from core.storage import Storage
from core.video import StreamCopyWriter, StreamEncoder, VideoError, codec_by_name, media_facts, probe
from core.workspace import Workspace
from export.errors import EpisodeExportError, ExportError
from export.integrity import check_finite_columns, episode_digest, shard_record, workspace_media
from export.options import check_options, reencode_codec
from export.ownership import FAILURES, MANIFEST, PIECES, SHARD_RECORD, ExportLock, open_export_folder, write_marker
from export.videos import place_video
from transforms.balance import mixture_weights
from transforms.sketch import StreamingStats, method_note, read_stats, write_stats
from transforms.stats import STAT_KEYS, feature_stats, fill_unsupervised, histogram_stats
from transforms.window import WindowSpec, chunk_weights, gather_windows

CODEBASE_VERSION = "v3.0"
CHUNKS_SIZE = 1000
DATA_FILE_SIZE_MB = 100
VIDEO_FILE_SIZE_MB = 200
DEFAULT_SHARD_FRAMES = 200_000
SHARD_FORMAT = 4  # what a shard's files look like for given inputs; a rerun rebuilds shards of another format
WINDOW = WindowSpec()  # history −48, −32, −16, 0 and a 50-step action chunk (ARCHITECTURE.md §4)
EMBODIMENT_GROUP = {"robot": "robot", "human": "human"}


def video_key(role: str) -> str:
    return f"observation.images.{role}"


def _feature(dtype: str, shape: tuple[int, ...], names) -> dict:
    return {"dtype": dtype, "shape": list(shape), "names": names}


_EXPORTED = schemas.EXPORT_FEATURES
STATE, STATE_VALID = _EXPORTED["state"], _EXPORTED["state_mask"]
ACTION, ACTION_VALID = _EXPORTED["action"], _EXPORTED["action_mask"]
CAMERA_POSE, CAMERA_POSE_VALID = _EXPORTED["camera_pose"], _EXPORTED["camera_pose_valid"]
_POSE23, _POSE9 = list(schemas.STATE_NAMES), list(schemas.CAMERA_POSE_NAMES)
# exported feature -> (frame-table column, LeRobot feature entry); masks are bool under `valid.` (schemas)
VECTOR_FEATURES = {
    _EXPORTED[column]: (column, _feature(dtype, shape, names))
    for column, dtype, shape, names in (
        ("state", "float32", (schemas.STATE_DIM,), _POSE23),
        ("state_mask", "bool", (schemas.STATE_DIM,), _POSE23),
        ("action", "float32", (schemas.STATE_DIM,), _POSE23),
        ("action_mask", "bool", (schemas.STATE_DIM,), _POSE23),
        ("camera_pose", "float32", (schemas.CAMERA_POSE_DIM,), _POSE9),
        ("camera_pose_valid", "bool", (1,), None),
        ("base_velocity", "float32", (2,), list(schemas.BASE_VELOCITY_NAMES)),
        ("base_velocity_valid", "bool", (1,), None),
        ("subtask_index", "int64", (1,), None),
    )
}
STAT_MASKS = dict(schemas.EXPORT_VALIDITY)  # what masks which feature in the statistics
DICTIONARY_COLUMNS = ["episode_index", "task_index", "subtask_index", *STAT_MASKS.values()]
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
    failed: list[dict] = field(default_factory=list)  # episode_id, shard, error, reason

    @property
    def ok(self) -> bool:
        return not self.failed

    def report(self) -> str:
        lines = [f"exported {len(self.shards)} shard(s) to {self.root}"]
        for s in self.shards:
            kept = " (unchanged, kept)" if s.get("kept") else ""
            lines.append(
                f"  {s['name']}: {s['source']} ({s['group']}), {s['episodes']} episodes, {s['frames']} frames, "
                f"cameras {', '.join(s['cameras'])}{kept}"
            )
        if self.failed:
            shards = sorted({f["shard"] for f in self.failed})
            lines.append(
                f"FAILED: {len(self.failed)} episode(s); shard(s) {', '.join(shards)} not written, "
                "mixture.json not written"
            )
            lines += [
                f"  FAILED {f['episode_id']}: {f['reason'].removeprefix(f['episode_id'] + ': ')}" for f in self.failed
            ]
        return "\n".join(lines)


ROLE_LABEL = {"front": "front", "left_wrist": "lwrist", "right_wrist": "rwrist"}


def shard_group(ep: dict, resize=None, fps: int | None = None) -> tuple:
    """What the episodes of one shard share: LeRobot keeps one fps and one shape per camera per dataset.

    (source, fps — unless --fps brings every episode to one —, and each camera role the episode has
    with its height and width — unless --resize brings them to one)."""
    cameras = {c["role"]: (c["height"], c["width"]) for c in ep["cameras"]}
    roles = tuple((r, None if resize else cameras[r]) for r in schemas.CAMERA_ROLES if r in cameras)
    return ep["source"], None if fps else ep["fps"], roles


def _group_label(group: tuple, siblings: list[tuple]) -> str:
    """What sets this group apart from the source's other groups: its fps, its cameras, or both."""
    _, fps, roles = group
    parts = [f"{fps}fps"] if len({g[1] for g in siblings}) > 1 else []
    if len({g[2] for g in siblings}) > 1:
        parts += [ROLE_LABEL[role] + (f"{shape[0]}x{shape[1]}" if shape else "") for role, shape in roles]
    return "-".join(parts) or "nocamera"


def plan_shards(episodes: list[dict], shard_frames: int, resize=None, fps: int | None = None) -> list[ShardPlan]:
    """Whole episodes per shard, in episode-id order; a new shard when the next overflows.

    A shard holds one source's episodes of one `shard_group` (fps, camera roles and sizes), so mixed
    robots or vendors export with no flags and every video is still stream-copied. Where a source has
    one group its shards are `<source>-0000`, …; where it has several, each group's name says what it
    holds, e.g. `robocoin-front720x1280-lwrist480x640-rwrist480x640-0000` or `robocoin-25fps-…`."""
    plans: list[ShardPlan] = []
    by_group: dict[tuple, list[dict]] = {}
    for ep in sorted(episodes, key=lambda e: (e["episode_id"], (e.get("_clip") or (0, 0))[0])):
        by_group.setdefault(shard_group(ep, resize, fps), []).append(ep)
    siblings: dict[str, list[tuple]] = {}
    for group in by_group:
        siblings.setdefault(group[0], []).append(group)
    labels = {g: _group_label(g, siblings[g[0]]) for g in by_group}
    for group, eps in sorted(by_group.items(), key=lambda kv: (kv[0][0], labels[kv[0]])):
        source = group[0]
        prefix = source if len(siblings[source]) == 1 else f"{source}-{labels[group]}"
        current: list[dict] = []
        frames = 0
        count = 0
        for ep in eps + [None]:
            length = ep.get("_frames", ep["frame_count"]) if ep else 0
            if current and (ep is None or frames + length > shard_frames):
                group_name = EMBODIMENT_GROUP[current[0]["embodiment"]]
                plans.append(ShardPlan(source, f"{prefix}-{count:04d}", group_name, current))
                current, frames, count = [], 0, count + 1
            if ep is not None:
                current.append(ep)
                frames += length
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


class _VideoFiles:
    """One camera's `videos/<key>/chunk-XXX/file-YYY.mp4` sequence.

    Default: one file per episode, hard-linked (or copied) from the workspace when it already fits —
    the layout LeRobot's own aggregation writes with `concatenate_videos=False`; nothing is re-muxed.
    `concat=True`: episodes are re-muxed into files rolled over by size (LeRobot's default layout,
    fewer files for the Hub).
    """

    def __init__(self, root: Path, key: str, fps: int, concat: bool = False, videos: str = "link") -> None:
        self.root, self.key, self.fps, self.concat, self.videos = root, key, fps, concat, videos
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

    def append(self, source: Path, expected_frames: int, on_grid: bool, shared: bool = False) -> dict:
        """Place one episode's mp4; `on_grid`: it holds `expected_frames` frames at k/fps from 0
        (measured when it entered the workspace, or by the episode's export stage); `shared`: it is
        the workspace's own file (export/videos.py)."""
        if not self.concat:
            return self._place(source, expected_frames, on_grid, shared)
        return self._append_concat(source, expected_frames)

    def _place(self, source: Path, expected_frames: int, on_grid: bool, shared: bool) -> dict:
        if self.used:
            self._next_file()
        self.used = True
        path = self._path()
        path.parent.mkdir(parents=True, exist_ok=True)
        self.first_file = self.first_file or path
        if on_grid:
            place_video(source, path, self.videos, shared)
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


def _episode_table(
    ws: Workspace, ep: dict, fps: int, columns: list[str] | None = None
) -> tuple[pa.Table, int, int, int]:
    """The rows of one exported episode: its clip, every `step`-th frame for a lower `fps`.

    Returns (table, clip start, clip end, step); the table's frame_index is the source's.
    """
    table = ws.read_table(ep["frames_path"], columns=columns)
    total = table.num_rows
    if total != ep["frame_count"]:
        raise ExportError(f"{ep['episode_id']}: frame table has {total} rows, catalog says {ep['frame_count']}")
    start, end = ep.get("_clip") or (0, total)
    if not 0 <= start < end <= total:
        raise ExportError(f"{ep['episode_id']}: clip [{start}, {end}) is outside its {total} frames")
    if ep["fps"] % fps:
        raise ExportError(
            f"{ep['episode_id']}: recorded at {ep['fps']} fps, which {fps} fps does not divide "
            "(frames are selected, not invented)"
        )
    step = ep["fps"] // fps
    table = table.slice(start, end - start)
    if step > 1:
        table = table.take(pa.array(np.arange(0, end - start, step)))
    return table, start, end, step


def _next_frame_actions(
    action: np.ndarray, action_mask: np.ndarray, state: np.ndarray, state_mask: np.ndarray, dims: list[int]
):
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
        "column_indexes": [
            {
                "name": None,
                "field_name": None,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": {"encoding": "UTF-8"},
            }
        ],
        "columns": [
            {"name": column, "field_name": column, "pandas_type": "int64", "numpy_type": "int64", "metadata": None},
            {
                "name": index_name,
                "field_name": index_name,
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "attributes": {},
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.0.0",
    }
    schema = pa.schema(
        [(column, pa.int64()), (index_name, pa.string())], metadata={b"pandas": json.dumps(pandas_meta).encode()}
    )
    table = pa.table({column: list(mapping.values()), index_name: list(mapping.keys())}, schema=schema)
    pq.write_table(table, path)


def _reencode(
    source: Path, start: int, end: int, size: tuple[int, int], fps: int, codec: str, out: Path, step: int = 1
) -> Path:
    """Frames start, start + step, … < end of `source`, resized to `size` (H, W), encoded once into `out`.

    Frames are counted in decode order (the workspace's mp4s hold exactly one frame per row), so the
    result has exactly end − start frames or this raises.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    height, width = size
    encoder = StreamEncoder(out, width, height, fps, codec_by_name(reencode_codec(codec)))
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


# -- step 1: one episode's piece (any executor) ---------------------------------------------------

PIECE_VIDEO_FACTS = ("timestamps_on_grid", "image_histogram", "image_histogram_frames")  # of core.video.media_facts


@dataclass(frozen=True)
class EpisodeExportJob:
    """One episode of one shard for `export_episode`; plain data, so executors can ship it anywhere."""

    workspace: str  # a path or URI another process re-opens (Workspace.location)
    episode: dict  # the catalog row; `_clip` = [start, end) frames when exporting a selection
    shard: str
    position: int  # its episode_index in the shard
    roles: tuple[str, ...]
    fps: int
    resize: tuple[int, int] | None
    out: str  # the export's storage (a path or URI)
    piece: str  # the piece's folder, relative to `out`

    @property
    def episode_id(self) -> str:
        return self.episode["episode_id"]

    def describe(self) -> str:
        return f"episode {self.episode_id} (shard {self.shard})"


def export_episode(job: EpisodeExportJob) -> dict:
    """The stage: write the episode's piece (rows, re-encoded videos if any, window values) and
    return its record. A piece is written whole or not at all, and one already there is reused."""
    out = Storage.at(job.out)
    record = f"{job.piece}/piece.json"
    if out.exists(record):  # this episode finished in an earlier, interrupted run
        return json.loads(out.read_text(record))
    try:
        with out.staged_dir(job.piece) as tmp:
            piece = _episode_piece(Workspace(job.workspace), job, tmp)
    except (ExportError, VideoError, OSError, pa.ArrowException) as exc:
        message = str(exc) if job.episode_id in str(exc) else f"{job.episode_id}: {exc}"
        raise EpisodeExportError(message, path=job.episode["frames_path"], episode=job.episode_id) from exc
    # The record comes last, on its own: on an object store the folder's files appear one by one, so
    # only a record written after all of them proves the piece complete.
    out.write_text(json.dumps(piece), record)
    return piece


def _episode_columns(ws: Workspace, ep: dict, fps: int) -> tuple[dict[str, np.ndarray], int, int, int]:
    """The episode's feature columns as exported (clip, every `step`-th frame, next-frame actions
    recomputed on the kept frames); returns (columns, clip start, clip end, step)."""
    frames, clip_start, clip_end, step = _episode_table(ws, ep, fps)
    if not np.array_equal(_column(frames, "frame_index", None), np.arange(clip_start, clip_end, step)):
        raise ExportError(f"{ep['episode_id']}: frame_index is not consecutive from 0")
    cols = {}
    for key, (src, feat) in VECTOR_FEATURES.items():
        width = feat["shape"][0] if feat["shape"] != [1] else None
        cols[key] = _column(frames, src, width).astype(np.dtype(feat["dtype"]))
    check_finite_columns(  # the frame table may have been edited since ingest checked it
        cols, STAT_MASKS, ep["episode_id"], ws.join(ep["frames_path"]), lambda row: clip_start + row * step
    )
    cols[ACTION], cols[ACTION_VALID] = _next_frame_actions(
        cols[ACTION],
        cols[ACTION_VALID],
        cols[STATE],
        cols[STATE_VALID],
        (ep.get("action_next_frame_dims") or []) if step > 1 else [],
    )
    return cols, clip_start, clip_end, step


def window_arrays(cols: dict[str, np.ndarray], human: bool) -> dict[str, np.ndarray]:
    """The values of the episode's training windows (every frame a window start), as rows with
    masks and integer weights, for the per-source normalization statistics.

    Human windows are re-anchored, so every window's values differ: one row per window position.
    Robot windows only repeat frames (fixed robot frames), so each frame is one row weighted by how
    many windows hold it (`chunk_weights`) — the same statistics, exactly, without the K× copy.
    """
    state, state_mask = cols[STATE].astype(np.float64), cols[STATE_VALID].astype(bool)
    action, action_mask = cols[ACTION].astype(np.float64), cols[ACTION_VALID].astype(bool)
    n = len(state)
    if not human:
        return {
            "state": state,
            "state_mask": state_mask,
            "state_weight": np.ones(n, np.int64),
            "action": action,
            "action_mask": action_mask,
            "action_weight": chunk_weights(n, WINDOW),
        }
    w = gather_windows(
        state, state_mask, action, action_mask, cols[CAMERA_POSE], cols[CAMERA_POSE_VALID], WINDOW, reanchor=True
    )
    return {  # no weights: every row counts once (and the quantiles take numpy's O(n) selection path)
        "state": w.state,
        "state_mask": w.state_mask,
        "action": w.action.reshape(-1, schemas.STATE_DIM),
        "action_mask": w.action_mask.reshape(-1, schemas.STATE_DIM),
    }


def _add_windows(state: StreamingStats, action: StreamingStats, arrays) -> None:
    """Add `window_arrays` output (a dict, or the piece's npz) to the accumulators."""
    state.add(arrays["state"], arrays["state_mask"], arrays.get("state_weight"))
    action.add(arrays["action"], arrays["action_mask"], arrays.get("action_weight"))


def _workspace_video_facts(ws: Workspace, cam: dict, frames: int, fps: int) -> dict:
    """Grid and histogram facts of a workspace mp4: from the catalog when they were measured at ingest
    and the file has not changed size since; measured now otherwise (a demux and a few decodes)."""
    rel = cam["media_path"]
    recorded = (
        cam.get("timestamps_on_grid") is not None and cam.get("image_histogram") and cam.get("media_bytes") is not None
    )
    if recorded and cam["frame_count"] == frames and ws.storage.size(rel) == cam["media_bytes"]:
        return {k: cam[k] for k in PIECE_VIDEO_FACTS}
    try:
        with ws.local_path(rel) as media:
            facts = media_facts(media, frames, fps)
    except VideoError as exc:
        raise ExportError(str(exc)) from exc
    if facts["frame_count"] != frames:
        raise ExportError(f"{ws.join(rel)}: has {facts['frame_count']} video frames, the frame table has {frames} rows")
    return {k: facts[k] for k in PIECE_VIDEO_FACTS}


def _episode_piece(ws: Workspace, job: EpisodeExportJob, tmp: Path) -> dict:
    ep = job.episode
    cols, clip_start, clip_end, step = _episode_columns(ws, ep, job.fps)
    n = len(cols[STATE])
    spans = len(ep["subtasks"] or [])
    if cols["subtask_index"].max(initial=-1) >= spans:
        raise ExportError(
            f"{ep['episode_id']}: subtask_index {cols['subtask_index'].max()} but the episode has {spans} subtasks"
        )
    # An internal file read once by the shard writer: no dictionary pages or statistics (float columns
    # would only pay for them), no compression.
    pq.write_table(
        _arrow_table(cols), tmp / "data.parquet", compression="none", use_dictionary=False, write_statistics=False
    )
    # The episode's training-window statistics, as mergeable sketches: a piece's size does not grow
    # with the K windows each frame is in, and the shard writer holds no window values.
    window_state, window_action = StreamingStats(schemas.STATE_DIM), StreamingStats(schemas.STATE_DIM)
    _add_windows(window_state, window_action, window_arrays(cols, ep["embodiment"] == "human"))
    write_stats(tmp / WINDOW_STATS_FILE, state=window_state, action=window_action)
    whole = (clip_start, clip_end) == (0, ep["frame_count"]) and step == 1
    cams = {c["role"]: c for c in ep["cameras"]}
    videos = {}
    for role in job.roles:
        cam = cams[role]
        if not ws.exists(cam["media_path"]):
            raise ExportError(f"{ep['episode_id']}: media file missing: {ws.join(cam['media_path'])}")
        if ws.storage.is_local:  # a link out of the workspace would ship (or link) a file from elsewhere
            workspace_media(ws.storage.local_root, ws.storage.local_root / cam["media_path"], ep["episode_id"])
        native = (cam["height"], cam["width"])
        shape = tuple(job.resize) if job.resize else native
        if whole and shape == native:  # used as it is: nothing decoded when ingest measured it
            videos[role] = {
                "file": cam["media_path"],
                "in": "workspace",
                "shape": list(shape),
                "codec": cam["codec"],
                **_workspace_video_facts(ws, cam, n, job.fps),
            }
            continue
        # a clip, a new size or a lower fps: the one re-encode, of just the frames kept
        with ws.local_path(cam["media_path"]) as media:
            out = _reencode(media, clip_start, clip_end, shape, job.fps, cam["codec"], tmp / f"{role}.mp4", step)
        facts = media_facts(out, n, job.fps)
        if facts["frame_count"] != n:
            raise ExportError(f"{ws.join(cam['media_path'])}: re-encoded {facts['frame_count']} frames for {n} rows")
        videos[role] = {
            "file": out.name,
            "in": "piece",
            "shape": list(shape),
            "codec": probe(out).codec,
            **{k: facts[k] for k in PIECE_VIDEO_FACTS},
        }
    return {"episode_id": ep["episode_id"], "frames": n, "clip": [clip_start, clip_end], "videos": videos}


def _arrow_table(cols: dict[str, np.ndarray]) -> pa.Table:
    arrays = {}
    for key, arr in cols.items():
        if arr.ndim == 2:
            arrays[key] = pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])
        else:
            arrays[key] = pa.array(arr)
    return pa.table(arrays)


# -- step 2: the single writer of a shard ---------------------------------------------------------


def _assemble_shard(
    ws: Workspace,
    plan: ShardPlan,
    roles: list[str],
    fps: int,
    out: Storage,
    pieces: list[tuple[str, dict]],
    dest: Path,
    concat_videos: bool = False,
    videos_mode: str = "link",
) -> tuple[dict, StreamingStats, StreamingStats]:
    """Merge the shard's episode pieces, in order, into a LeRobot v3.0 dataset at `dest`; returns
    the shard's manifest entry and its window statistics accumulators."""
    tasks: dict[str, int] = {}
    for ep in plan.episodes:
        tasks.setdefault(ep["task"] or "", len(tasks))
    subtasks: dict[str, int] = {}  # shard-wide subtask text -> index (meta/subtasks.parquet)
    for ep in plan.episodes:
        for span in ep["subtasks"] or []:
            subtasks.setdefault(span["text"], len(subtasks))

    data_path = dest / "data" / "chunk-000" / "file-000.parquet"
    data_path.parent.mkdir(parents=True)
    videos = {role: _VideoFiles(dest, video_key(role), fps, concat_videos, videos_mode) for role in roles}
    digests = []  # per episode: its rows and task text as written (export/integrity.py)
    episode_rows = []
    episode_stats: list[dict[str, tuple[dict, list[int] | None]]] = []  # per episode: feature -> (stats, valid counts)
    # shard statistics streamed episode by episode (exact moments, sketched quantiles): bounded memory
    shard_stats: dict[str, StreamingStats] = {}
    histograms = {role: np.zeros(3 * 256, dtype=np.int64) for role in roles}
    histogram_frames = dict.fromkeys(roles, 0)
    camera_shapes: dict[str, tuple[int, int]] = {}
    window_state, window_action = StreamingStats(schemas.STATE_DIM), StreamingStats(schemas.STATE_DIM)
    writer = None
    index = 0
    try:
        for episode_index, (ep, (piece_dir, piece)) in enumerate(zip(plan.episodes, pieces, strict=True)):
            if piece["episode_id"] != ep["episode_id"]:
                raise ExportError(f"{out.join(piece_dir)}: piece of {piece['episode_id']}, expected {ep['episode_id']}")
            table = out.read_table(f"{piece_dir}/data.parquet")
            n = table.num_rows
            cols = {}
            for key, (_, feat) in VECTOR_FEATURES.items():
                cols[key] = _column(table, key, feat["shape"][0] if feat["shape"] != [1] else None)
            frame_index = np.arange(n, dtype=np.int64)
            cols["timestamp"] = (frame_index / fps).astype(np.float32)
            cols["frame_index"] = frame_index
            cols["episode_index"] = np.full(n, episode_index, dtype=np.int64)
            cols["index"] = np.arange(index, index + n, dtype=np.int64)
            cols["task_index"] = np.full(n, tasks[ep["task"] or ""], dtype=np.int64)
            # Frame tables index the episode's own span list; the shard indexes its subtask table.
            to_shard = np.array([subtasks[span["text"]] for span in ep["subtasks"] or []] + [-1], dtype=np.int64)
            cols["subtask_index"] = to_shard[cols["subtask_index"].astype(np.int64)]  # -1 maps to the trailing -1
            digests.append(episode_digest(cols, ep["task"] or ""))
            table = _arrow_table(cols)
            if writer is None:
                # dictionary pages only where values repeat (float vectors never do: they would be tried and dropped)
                writer = pq.ParquetWriter(
                    data_path, table.schema, compression="snappy", use_dictionary=DICTIONARY_COLUMNS
                )
            writer.write_table(table)  # one row group per episode, as LeRobot writes it
            for key, arr in cols.items():
                _stream(shard_stats, key, arr, cols.get(STAT_MASKS.get(key)))
            episode_stats.append({key: feature_stats(arr, cols.get(STAT_MASKS.get(key))) for key, arr in cols.items()})
            with out.local_path(f"{piece_dir}/{WINDOW_STATS_FILE}") as path:
                state_part, action_part = read_stats(path, "state", "action")
            window_state.merge(state_part)
            window_action.merge(action_part)

            row = {
                "episode_index": episode_index,
                "tasks": [ep["task"] or ""],
                "length": n,
                "data/chunk_index": 0,
                "data/file_index": 0,
                "dataset_from_index": index,
                "dataset_to_index": index + n,
            }
            for role in roles:
                video = piece["videos"][role]
                shape = tuple(video["shape"])
                if camera_shapes.setdefault(role, shape) != shape:
                    raise ExportError(
                        f"{ep['episode_id']}: {role} is {shape}, other episodes are {camera_shapes[role]}"
                    )
                # a local file to link or re-mux (a download where the workspace or export is remote)
                store, rel = (
                    (ws.storage, video["file"]) if video["in"] == "workspace" else (out, f"{piece_dir}/{video['file']}")
                )
                with store.local_path(rel) as media:
                    shared = video["in"] == "workspace" and store.is_local
                    if shared:  # the file itself, links resolved (and confined to the workspace)
                        media = workspace_media(store.local_root, media, ep["episode_id"])
                    row.update(videos[role].append(media, n, video["timestamps_on_grid"], shared))
                histograms[role] += np.asarray(video["image_histogram"], dtype=np.int64)
                histogram_frames[role] += video["image_histogram_frames"]
                episode_stats[-1][video_key(role)] = (
                    histogram_stats(video["image_histogram"], video["image_histogram_frames"]),
                    None,
                )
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
    meta.mkdir()
    _write_indexed_table(tasks, "task", "task_index", meta / "tasks.parquet")
    _write_indexed_table(subtasks, "subtask", "subtask_index", meta / "subtasks.parquet")
    features = {key: feat for key, (_, feat) in VECTOR_FEATURES.items()}
    for role in roles:
        info = probe(videos[role].first_file)
        h, w = camera_shapes[role]
        features[video_key(role)] = {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": info.codec or pieces[0][1]["videos"][role]["codec"],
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

    # Statistics exact over the shard, masked values excluded, in LeRobot's shape; the same per episode
    # in meta/episodes' stats/* columns, from which LeRobot's edit and merge tools rebuild stats.json.
    stats, valid_counts, methods = {}, {}, set()
    for key in [k for k in features if k in shard_stats]:
        stats[key] = shard_stats[key].result()
        methods.add(shard_stats[key].method())
        if STAT_MASKS.get(key):
            valid_counts[key] = stats[key]["count"]
        stats[key]["count"] = [index]  # LeRobot's count: the frames, shape (1,)
    for role in roles:
        stats[video_key(role)] = histogram_stats(histograms[role].reshape(3, 256), histogram_frames[role])
    stats = {key: stats[key] for key in features if key in stats}  # LeRobot's order: that of the features
    (meta / "stats.json").write_text(json.dumps(stats, indent=4))
    (meta / "episodes" / "chunk-000").mkdir(parents=True)
    for row, per_feature in zip(episode_rows, episode_stats, strict=True):
        stats_columns = {}
        for key in stats:
            values, counted = per_feature[key]
            if counted is not None:
                values = fill_unsupervised(values, counted, stats[key])
            stats_columns.update({f"stats/{key}/{stat}": values[stat] for stat in STAT_KEYS})
        tail = {k: row.pop(k) for k in ("meta/episodes/chunk_index", "meta/episodes/file_index")}
        row.update(stats_columns)
        row.update(tail)  # LeRobot's column order: bookkeeping, videos, stats, then the episodes file
    pq.write_table(
        pa.Table.from_pylist(episode_rows, schema=_episodes_schema(episode_rows[0], features)),
        meta / "episodes" / "chunk-000" / "file-000.parquet",
    )
    method = "tdigest" if "tdigest" in methods else "exact"
    (meta / ACTIVESCALE_STATS).write_text(json.dumps(_stats_notes(index, valid_counts, method), indent=1))
    # the shard's training-window statistics, for mixture.json: a rerun that keeps the shard reads these
    write_stats(meta / WINDOW_STATS_FILE, state=window_state, action=window_action)

    shard = {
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
        "_episode_digests": digests,
    }
    return shard, window_state, window_action


ACTIVESCALE_STATS = "activescale_stats.json"  # under meta/: what LeRobot's stats.json has no place for
WINDOW_STATS_FILE = "activescale_window_stats.parquet"  # a piece's, and under a shard's meta/, its own


def _stream(accumulators: dict[str, StreamingStats], key: str, values: np.ndarray, valid) -> None:
    """Add one episode's column to the shard's accumulator of it (a row mask masks every dimension)."""
    v = np.asarray(values)
    v = v.reshape(len(v), -1)
    acc = accumulators.setdefault(key, StreamingStats(v.shape[1]))
    if valid is not None:
        valid = np.asarray(valid, dtype=bool).reshape(len(v), -1)
        if valid.shape[1] != v.shape[1]:
            valid = np.repeat(valid[:, :1], v.shape[1], axis=1)
    acc.add(v, valid)


def _episodes_schema(row: dict, features: dict) -> pa.Schema:
    """meta/episodes' columns with the types LeRobot's own writer gives them (stats as float lists,
    image stats nested (3, 1, 1), counts as int64 lists), whatever Python values a column holds."""
    fields = []
    for name, value in row.items():
        if name.startswith("stats/"):
            _, key, stat = name.split("/")
            if stat == "count":
                kind = pa.list_(pa.int64())
            elif features[key]["dtype"] in ("video", "image"):
                kind = pa.list_(pa.list_(pa.list_(pa.float64())))
            else:
                kind = pa.list_(pa.float64())
        elif name == "tasks":
            kind = pa.list_(pa.string())
        else:
            kind = pa.float64() if isinstance(value, float) else pa.int64()
        fields.append(pa.field(name, kind))
    return pa.schema(fields)


def _stats_notes(frames: int, valid_counts: dict[str, list[int]], method: str) -> dict:
    """meta/activescale_stats.json: the per-dimension valid counts LeRobot's (1,)-shaped `count` cannot
    hold, and how the statistics beside it were computed."""
    return {
        "format": "activescale-stats/2",
        "frames": frames,
        "valid_count": valid_counts,
        "masks": {key: STAT_MASKS[key] for key in valid_counts},
        "method": "over the shard, streamed episode by episode: masked values excluded from min, max, mean, std "
        "and the quantiles; count = frames, as LeRobot defines it. Per episode (meta/episodes) exact",
        "quantile_method": method_note(method),
        "episode_stats": "meta/episodes stats/* columns are the same per episode; a dimension with no valid value "
        "in an episode carries the shard's statistics of that dimension there, so LeRobot's "
        "frame-weighted merge is not pulled toward a placeholder",
    }


def _shard_fps(plan: ShardPlan) -> int:
    fps_values = {e["fps"] for e in plan.episodes}
    if len(fps_values) != 1:
        raise ExportError(
            f"shard {plan.name}: episodes have different fps {sorted(fps_values)} (pass --fps to convert)"
        )
    return fps_values.pop()


def _signature(plan: ShardPlan, resize, fps, concat_videos, videos: str = "link") -> str:
    """What a shard was made from; an existing shard with the same signature is kept on a rerun."""
    parts = {
        "exporter": __version__,
        "shard_format": SHARD_FORMAT,
        "resize": list(resize) if resize else None,
        "fps": fps,
        "concat_videos": concat_videos,
        "videos": videos,
        "episodes": [
            [e["episode_id"], e["content_hash"], list(e.get("_clip") or (0, e["frame_count"]))] for e in plan.episodes
        ],
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


EXPORT_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def _normalization(shards: list[dict]) -> dict:
    """Per-source state and action statistics over training windows (human: re-anchored), masked
    values excluded, exact over every window of every shard of the source (merged, not averaged)."""
    out = {}
    for source in sorted({s["source"] for s in shards}):
        state, action = StreamingStats(schemas.STATE_DIM), StreamingStats(schemas.STATE_DIM)
        for s in shards:
            if s["source"] == source:
                state.merge(s["_window_stats"][0])
                action.merge(s["_window_stats"][1])
        out[source] = {
            "state": state.result(),
            "action": action.result(),
            "method": method_note("tdigest" if "tdigest" in (state.method(), action.method()) else "exact"),
        }
    return out


def _selected(ws: Workspace, name: str, episodes: list[dict]) -> list[dict]:
    """The catalog rows a selection names, one per clip (`_clip` = [start, end) frames)."""
    rel = f"selections/{name}.parquet"
    path = ws.join(rel)
    if not ws.exists(rel):
        have = sorted(Path(p).stem for p in ws.storage.glob("selections/*.parquet"))
        raise ExportError(
            f"{path}: no selection named {name!r} (have {have or 'none'}; run `activescale curate` first)"
        )
    rows = ws.read_table(rel).to_pylist()
    by_id = {e["episode_id"]: e for e in episodes}
    out = []
    for r in rows:
        ep = by_id.get(r["episode_id"])
        if ep is None:
            raise ExportError(f"{path}: selects {r['episode_id']!r}, which is not in the workspace catalog")
        start = r.get("clip_start") or 0
        end = r.get("clip_end") if r.get("clip_end") is not None else ep["frame_count"]
        out.append(
            {**ep, "_clip": (int(start), int(end)), "_frames": int(end) - int(start), "_priority": r.get("priority")}
        )
    if not out:
        raise ExportError(f"{path}: the selection is empty")
    return out


def _kept_shard(out: Storage, plan: ShardPlan, signature: str) -> dict | None:
    """The manifest entry of a shard already at its place with this signature (a rerun keeps it)."""
    record = f"{plan.name}/{SHARD_RECORD}"
    if not all(
        out.exists(f"{plan.name}/{rel}") for rel in (SHARD_RECORD, "meta/info.json", f"meta/{WINDOW_STATS_FILE}")
    ):
        return None
    try:
        stored = json.loads(out.read_text(record))
        return stored["shard"] if stored.get("signature") == signature else None
    except (ValueError, KeyError):
        return None


def _kept_window_stats(out: Storage, plan: ShardPlan) -> tuple[StreamingStats, StreamingStats]:
    """Window statistics of a kept shard, from the sketches it stored (no frame table is read)."""
    with out.local_path(f"{plan.name}/meta/{WINDOW_STATS_FILE}") as path:
        return read_stats(path, "state", "action")


def _swap_in(out: Storage, plan: ShardPlan, build) -> object:
    """Build a shard in a local staging folder with `build(folder)`, then put it in place (locally a
    rename: the old shard stays whole until the new one is complete); a failed build leaves nothing."""
    try:
        with out.staged_dir(plan.name) as folder:
            return build(folder)
    except (VideoError, OSError, pa.ArrowException) as exc:
        raise ExportError(f"shard {plan.name}: {exc}") from exc


@dataclass
class LeRobotExport:
    """A planned `export lerobot`: the episodes to run (`jobs`, each for `export_episode` on any
    executor), then `collect` for every result as it arrives (a shard is assembled by its single
    writer as soon as its last piece is in) and `finish` for the kept shards, the failures and the
    manifest. The app runs the jobs in between (`activescale.pipeline.export_lerobot`)."""

    workspace: Workspace
    store: Storage
    plans: list[ShardPlan]
    jobs: list[EpisodeExportJob]
    selection: str | None
    reencodes: bool  # some episode is re-encoded (a clip, --resize, --fps)
    concat_videos: bool
    signatures: dict[str, str]
    kept: dict[str, dict]  # shard name -> its manifest entry, for shards already in place and unchanged
    layout: dict[str, tuple[int, list[str], str]]  # shard -> (fps, camera roles, pieces folder)
    videos: str = "link"  # --videos: how a workspace mp4 used as it is is placed (export/videos.py)
    lock: ExportLock | None = None  # held from planning until `close`
    pieces: dict[str, dict[int, dict]] = field(default_factory=dict)
    waiting: dict[str, int] = field(default_factory=dict)
    written: dict[str, dict] = field(default_factory=dict)
    failed: list[dict] = field(default_factory=list)

    @property
    def root(self):
        return self.store.local_root if self.store.is_local else self.store.uri

    def workers(self, executor: str, workers: int | None) -> int | None:
        """Episodes used as they are take a few file reads each: run them in this process unless told
        otherwise (starting worker processes would cost more than the work); re-encodes use every core."""
        if self.store.process_local and (executor != "local" or (workers or 1) > 1):
            raise ExportError(
                f"{self.store.uri} exists in this process only: export to it with --workers 1 "
                "(no worker processes, no Ray)"
            )
        if workers is None and executor == "local" and not self.reencodes:
            return 1
        return workers

    def collect(self, job: EpisodeExportJob, piece: dict | None, error) -> None:
        """One episode's result (`error`: the executor's JobError, or None)."""
        if error is not None:
            self.failed.append(
                {
                    "episode_id": job.episode_id,
                    "shard": job.shard,
                    "source": job.episode["source"],
                    "input_path": job.episode["input_path"],
                    "error": error.kind,
                    "reason": error.reason,
                }
            )
        else:
            self.pieces[job.shard][job.position] = piece
        self.waiting[job.shard] -= 1
        if self.waiting[job.shard] == 0 and not any(f["shard"] == job.shard for f in self.failed):
            self._assemble(next(p for p in self.plans if p.name == job.shard))

    def _done(self, plan: ShardPlan, state: StreamingStats, action: StreamingStats, shard: dict) -> None:
        if (
            self.selection is not None
        ):  # curate's priority per clip, aligned with "clips": a sampling weight for a trainer
            shard["clip_priority"] = [e.get("_priority") for e in plan.episodes]
        shard["_kept"] = plan.name in self.kept
        shard["_window_stats"] = (state, action)
        self.written[plan.name] = shard

    def _assemble(self, plan: ShardPlan) -> None:
        """The single writer of one shard, as soon as its last piece is in: so only the pieces of the
        shards still being exported are on disk at any time."""
        plan_fps, roles, pieces_dir = self.layout[plan.name]
        ordered = [(f"{pieces_dir}/{i:06d}", self.pieces[plan.name][i]) for i in range(len(plan.episodes))]

        def build(folder: Path):
            made = _assemble_shard(
                self.workspace, plan, roles, plan_fps, self.store, ordered, folder, self.concat_videos, self.videos
            )
            record = shard_record(self.signatures[plan.name], made[0], made[0].pop("_episode_digests"), folder)
            (folder / SHARD_RECORD).write_text(json.dumps(record, indent=1))
            return made

        shard, state, action = _swap_in(self.store, plan, build)
        self.store.remove(pieces_dir, recursive=True)  # the shard holds everything now
        self.pieces[plan.name].clear()
        self._done(plan, state, action, shard)

    def close(self) -> None:
        """Release the export lock (the export is over, whole or not)."""
        if self.lock is not None:
            self.lock.release()

    def finish(self, progress: bool = True) -> ExportSummary:
        """Kept shards' statistics, then the failures or the manifest."""
        from tqdm import tqdm

        store = self.store
        kept_plans = [p for p in self.plans if p.name in self.kept]
        for plan in tqdm(kept_plans, desc="kept shards", unit="shard", disable=not progress or not kept_plans):
            self._done(plan, *_kept_window_stats(self.store, plan), dict(self.kept[plan.name]))
        shards = [self.written[plan.name] for plan in self.plans if plan.name in self.written]  # plan order
        if self.failed:  # shards that are whole stay (a rerun keeps them); no manifest that would omit data
            now = datetime.now(UTC).replace(microsecond=0)
            rows = [
                {
                    **{k: f[k] for k in ("source", "input_path", "episode_id", "error", "reason")},
                    "stage": "export",
                    "failed_at": now,
                }
                for f in self.failed
            ]
            store.write_table(pa.Table.from_pylist(rows, schema=schemas.FAILURE), FAILURES)
            return ExportSummary(root=self.root, shards=[{**s, "kept": s["_kept"]} for s in shards], failed=self.failed)
        store.remove(FAILURES)  # an earlier run's failures are fixed now

        # Shards and pieces of an earlier export that this one no longer has would mislead a reader.
        names = {s["name"] for s in shards}
        for stale in store.listdir():  # hidden names (temporaries, pieces) are not listed
            if stale not in names and store.exists(f"{stale}/{SHARD_RECORD}"):  # only shards we wrote
                store.remove(stale, recursive=True)
        store.remove(PIECES, recursive=True)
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
        text = json.dumps(manifest, indent=2)
        store.write_text(text, MANIFEST)
        write_marker(store, hashlib.sha256(text.encode()).hexdigest())  # what --check compares mixture.json to
        return ExportSummary(
            root=self.root, shards=[{**m, "kept": s["_kept"]} for m, s in zip(manifest["shards"], shards)]
        )


def plan_export(
    workspace: Workspace,
    out: str | Path,
    name: str,
    *,
    shard_frames: int = DEFAULT_SHARD_FRAMES,
    selection: str | None = None,
    resize: tuple[int, int] | None = None,
    fps: int | None = None,
    concat_videos: bool = False,
    videos: str = "link",
) -> LeRobotExport:
    """Plan `out/name/` from the workspace (or from `selections/<selection>.parquet` of it): shards,
    their signatures, the shards a rerun keeps, and one job per episode of the others. Nothing is
    written but the export folder itself, its marker and its lock (held until `LeRobotExport.close`)."""
    if not EXPORT_NAME.fullmatch(name) or ".." in name:
        raise ExportError(
            f"--name {name!r}: an export name is letters, digits, '.', '_' and '-' (a folder under --out)"
        )
    episodes = workspace.episodes().to_pylist()
    if not episodes:
        raise ExportError(f"{workspace.episodes_path}: no episodes to export (run `activescale ingest` first)")
    if selection is not None:
        episodes = _selected(workspace, selection, episodes)
    check_options(episodes, resize, fps, videos)
    store, lock = open_export_folder(out, name)
    try:
        export = _plan_jobs(workspace, store, episodes, shard_frames, selection, resize, fps, concat_videos, videos)
    except BaseException:
        lock.release()
        raise
    export.lock = lock
    return export


def _plan_jobs(workspace, store, episodes, shard_frames, selection, resize, fps, concat_videos, videos):
    plans = plan_shards(episodes, shard_frames, resize, fps)
    for plan in plans:  # a shard replaces only a shard this exporter wrote
        if store.exists(plan.name) and not store.exists(f"{plan.name}/{SHARD_RECORD}"):
            raise ExportError(
                f"{store.join(plan.name)}: exists and was not written by activescale export (no {SHARD_RECORD}); "
                "it is left as it is: move it away, or export with another --out or --name"
            )
    signatures = {plan.name: _signature(plan, resize, fps, concat_videos, videos) for plan in plans}
    kept = {plan.name: k for plan in plans if (k := _kept_shard(store, plan, signatures[plan.name])) is not None}
    layout = {}
    jobs = []
    for plan in plans:
        plan_fps, roles = fps or _shard_fps(plan), _cameras_of(plan)
        pieces_dir = f"{PIECES}/{plan.name}-{signatures[plan.name][:16]}"
        layout[plan.name] = (plan_fps, roles, pieces_dir)
        if plan.name in kept:
            continue
        for position, ep in enumerate(plan.episodes):
            piece = f"{pieces_dir}/{position:06d}"
            jobs.append(
                EpisodeExportJob(
                    workspace.location, ep, plan.name, position, tuple(roles), plan_fps, resize, store.location, piece
                )
            )
    return LeRobotExport(
        workspace=workspace,
        store=store,
        plans=plans,
        jobs=jobs,
        selection=selection,
        reencodes=resize is not None or fps is not None or selection is not None,
        concat_videos=concat_videos,
        videos=videos,
        signatures=signatures,
        kept=kept,
        layout=layout,
        pieces={plan.name: {} for plan in plans},
        waiting={plan.name: len(plan.episodes) for plan in plans if plan.name not in kept},
    )
