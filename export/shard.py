"""The single writer of a shard: its episodes' pieces merged, in order, into one LeRobot dataset.

Global indices, video files (hard-linked when they already fit, re-muxed otherwise), the task and
subtask tables, info.json, and statistics exact over the shard (stats.json) and per episode
(meta/episodes' stats/* columns, from which LeRobot's edit and merge tools rebuild stats.json).
v3.0 by default; `ShardInputs.format` v2.1 writes the same rows, videos and statistics in v2.1's
per-episode layout (export/legacy.py).
"""

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

import schemas
from core.storage import Storage
from core.video import probe
from core.workspace import Workspace
from export.errors import ExportError
from export.features import (
    ACTIVESCALE_STATS,
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_FILE_SIZE_MB,
    DATA_PATH,
    DEFAULT_FEATURES,
    DICTIONARY_COLUMNS,
    STAT_MASKS,
    V21,
    VECTOR_FEATURES,
    VIDEO_FILE_SIZE_MB,
    VIDEO_PATH,
    WINDOW_STATS_FILE,
    vector_width,
)
from export.groot import embodiment_tag, write_modality
from export.integrity import episode_digest, workspace_media
from export.legacy import (
    SUBTASK_ANNOTATION_COLUMN,
    SUBTASK_ANNOTATION_FEATURE,
    data_file,
    subtask_annotation,
    v21_info,
    write_v21_meta,
)
from export.piece import Piece, arrow_table
from export.plan import ExportEpisode, ShardPlan
from export.stats import episodes_schema, stats_notes, stream
from export.videos import VideoFiles
from schemas.arrow import list_rows
from schemas.manifest import FileDigest, ShardEntry
from schemas.names import image_key
from transforms.sketch import StreamingStats, read_stats, write_stats
from transforms.stats import STAT_KEYS, feature_stats, fill_unsupervised, histogram_stats

Columns = dict[str, NDArray[Any]]
EpisodeStats = dict[str, tuple[dict[str, Any], list[int] | None]]  # feature -> (stats, valid counts)


@dataclass(frozen=True)
class ShardInputs:
    """What one shard is written from: its plan, its episodes' pieces (folder under `out`, record), and
    the options that shape its files."""

    workspace: Workspace
    plan: ShardPlan
    roles: list[str]  # camera roles, in schemas.CAMERA_ROLES order
    fps: int
    out: Storage  # the export's storage, holding the pieces
    pieces: list[tuple[str, Piece]]  # in episode order
    concat_videos: bool = False
    videos: str = "link"  # --videos (export/videos.py)
    format: str = CODEBASE_VERSION  # --format: v3.0, or v2.1 (export/legacy.py)

    @property
    def v21(self) -> bool:
        return self.format == V21


@dataclass
class AssembledShard:
    """A written shard: its manifest entry, each episode's digest (for its record) and its window
    statistics (for mixture.json's normalization)."""

    entry: ShardEntry
    episode_digests: list[str]
    video_digests: dict[str, FileDigest]  # videos placed whole: relative path -> the digest measured before
    window_state: StreamingStats
    window_action: StreamingStats


@dataclass
class _Building:
    """The shard being written: its lookup tables and what its episodes have added so far."""

    dest: Path
    inputs: ShardInputs
    tasks: dict[str, int]  # task text -> task_index (meta/tasks.parquet)
    subtasks: dict[str, int]  # shard-wide subtask text -> index (meta/subtasks.parquet)
    videos: dict[str, VideoFiles]
    digests: list[str] = field(default_factory=list)  # per episode: its rows and task text as written
    episode_rows: list[dict[str, Any]] = field(default_factory=list)
    episode_stats: list[EpisodeStats] = field(default_factory=list)
    # shard statistics streamed episode by episode (exact moments, sketched quantiles): bounded memory
    shard_stats: dict[str, StreamingStats] = field(default_factory=dict)
    histograms: dict[str, NDArray[np.int64]] = field(default_factory=dict)
    histogram_frames: dict[str, int] = field(default_factory=dict)
    camera_shapes: dict[str, tuple[int, ...]] = field(default_factory=dict)
    window_state: StreamingStats = field(default_factory=lambda: StreamingStats(schemas.STATE_DIM))
    window_action: StreamingStats = field(default_factory=lambda: StreamingStats(schemas.STATE_DIM))
    writer: pq.ParquetWriter | None = None
    index: int = 0  # the next frame's global index

    @property
    def data_path(self) -> Path:
        return self.dest / "data" / "chunk-000" / "file-000.parquet"

    @property
    def annotates_subtasks(self) -> bool:
        """v2.1 with subtasks: the GR00T annotation column indexing tasks.jsonl (export/legacy.py)."""
        return self.inputs.v21 and bool(self.subtasks)


def assemble_shard(inputs: ShardInputs, dest: Path) -> AssembledShard:
    """Merge the shard's episode pieces, in order, into a LeRobot v3.0 dataset at `dest`."""
    shard = _start(inputs, dest)
    try:
        for episode_index, (ep, (piece_dir, piece)) in enumerate(zip(inputs.plan.episodes, inputs.pieces, strict=True)):
            _add_episode(shard, episode_index, ep, piece_dir, piece)
    finally:
        if shard.writer is not None:
            shard.writer.close()
        for v in shard.videos.values():
            v.close()
    _write_meta(shard)
    placed = {rel: digest for v in shard.videos.values() for rel, digest in v.digests.items()}
    return AssembledShard(_entry(shard), shard.digests, placed, shard.window_state, shard.window_action)


def _start(inputs: ShardInputs, dest: Path) -> _Building:
    tasks: dict[str, int] = {}
    for ep in inputs.plan.episodes:
        tasks.setdefault(ep.row["task"] or "", len(tasks))
    subtasks: dict[str, int] = {}
    for ep in inputs.plan.episodes:
        for span in ep.row["subtasks"] or []:
            subtasks.setdefault(span["text"], len(subtasks))
    videos = {
        role: VideoFiles(dest, image_key(role), inputs.fps, inputs.concat_videos, inputs.videos)
        for role in inputs.roles
    }
    shard = _Building(dest, inputs, tasks, subtasks, videos)
    if inputs.v21:
        for v in videos.values():
            v.layout = V21
    shard.data_path.parent.mkdir(parents=True)
    shard.histograms = {role: np.zeros(3 * 256, dtype=np.int64) for role in inputs.roles}
    shard.histogram_frames = dict.fromkeys(inputs.roles, 0)
    return shard


def _episode_columns(shard: _Building, episode_index: int, ep: ExportEpisode, table: pa.Table) -> Columns:
    """A piece's rows as the shard holds them: global indices, the shard's task and subtask indices."""
    n = table.num_rows
    cols = {key: list_rows(table.column(key), vector_width(feat)) for key, (_, feat) in VECTOR_FEATURES.items()}
    frame_index = np.arange(n, dtype=np.int64)
    cols["timestamp"] = (frame_index / shard.inputs.fps).astype(np.float32)
    cols["frame_index"] = frame_index
    cols["episode_index"] = np.full(n, episode_index, dtype=np.int64)
    cols["index"] = np.arange(shard.index, shard.index + n, dtype=np.int64)
    cols["task_index"] = np.full(n, shard.tasks[ep.row["task"] or ""], dtype=np.int64)
    # Frame tables index the episode's own span list; the shard indexes its subtask table.
    spans = ep.row["subtasks"] or []
    to_shard = np.array([shard.subtasks[span["text"]] for span in spans] + [-1], dtype=np.int64)
    cols["subtask_index"] = to_shard[cols["subtask_index"].astype(np.int64)]  # -1 maps to the trailing -1
    if shard.annotates_subtasks:
        tasks = len(shard.tasks)
        cols[SUBTASK_ANNOTATION_COLUMN] = subtask_annotation(cols["task_index"], cols["subtask_index"], tasks)
    return cols


def _add_episode(shard: _Building, episode_index: int, ep: ExportEpisode, piece_dir: str, piece: Piece) -> None:
    out = shard.inputs.out
    if piece["episode_id"] != ep.episode_id:
        raise ExportError(f"{out.join(piece_dir)}: piece of {piece['episode_id']}, expected {ep.episode_id}")
    cols = _episode_columns(shard, episode_index, ep, out.read_table(f"{piece_dir}/data.parquet"))
    n = len(cols["index"])
    shard.digests.append(episode_digest(cols, ep.row["task"] or ""))
    _write_rows(shard, episode_index, arrow_table(cols))
    for key, arr in cols.items():
        stream(shard.shard_stats, key, arr, cols.get(STAT_MASKS.get(key)))
    shard.episode_stats.append({key: feature_stats(arr, cols.get(STAT_MASKS.get(key))) for key, arr in cols.items()})
    with out.local_path(f"{piece_dir}/{WINDOW_STATS_FILE}") as path:
        state_part, action_part = read_stats(path, "state", "action")
    shard.window_state.merge(state_part)
    shard.window_action.merge(action_part)
    row: dict[str, Any] = {
        "episode_index": episode_index,
        "tasks": [ep.row["task"] or ""],
        "length": n,
        "data/chunk_index": 0,
        "data/file_index": 0,
        "dataset_from_index": shard.index,
        "dataset_to_index": shard.index + n,
    }
    for role in shard.inputs.roles:
        row.update(_add_video(shard, ep, role, piece_dir, piece, n))
    row["meta/episodes/chunk_index"] = 0
    row["meta/episodes/file_index"] = 0
    shard.episode_rows.append(row)
    shard.index += n


def _write_rows(shard: _Building, episode_index: int, table: pa.Table) -> None:
    """v3.0: one row group per episode of the shard's data file, as LeRobot writes it; v2.1: a file per
    episode. Dictionary pages only where values repeat (float vectors never do: they would be tried
    and dropped)."""
    if shard.inputs.v21:
        path = shard.dest / data_file(episode_index)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, path, compression="snappy", use_dictionary=DICTIONARY_COLUMNS)
        return
    if shard.writer is None:
        shard.writer = pq.ParquetWriter(
            shard.data_path, table.schema, compression="snappy", use_dictionary=DICTIONARY_COLUMNS
        )
    shard.writer.write_table(table)


def _add_video(shard: _Building, ep: ExportEpisode, role: str, piece_dir: str, piece: Piece, n: int) -> dict[str, Any]:
    """Place one camera's video of the episode; returns its meta/episodes columns."""
    video = piece["videos"][role]
    shape = tuple(video["shape"])
    if shard.camera_shapes.setdefault(role, shape) != shape:
        raise ExportError(f"{ep.episode_id}: {role} is {shape}, other episodes are {shard.camera_shapes[role]}")
    # a local file to link or re-mux (a download where the workspace or export is remote)
    inputs = shard.inputs
    in_workspace = video["in"] == "workspace"
    store, rel = (
        (inputs.workspace.storage, video["file"]) if in_workspace else (inputs.out, f"{piece_dir}/{video['file']}")
    )
    with store.local_path(rel) as media:
        shared = in_workspace and store.is_local
        if shared:  # the file itself, links resolved (and confined to the workspace)
            media = workspace_media(store.local_root, media, ep.episode_id)
        size, sha256 = video.get("media_bytes"), video.get("media_sha256")  # absent in an older piece
        digest: FileDigest | None = None if size is None or sha256 is None else {"bytes": size, "sha256": sha256}
        columns = shard.videos[role].append(media, n, video["timestamps_on_grid"], shared, digest)
    shard.histograms[role] += np.asarray(video["image_histogram"], dtype=np.int64)
    shard.histogram_frames[role] += video["image_histogram_frames"]
    shard.episode_stats[-1][image_key(role)] = (
        histogram_stats(video["image_histogram"], video["image_histogram_frames"]),
        None,
    )
    return columns


def _features(shard: _Building) -> dict[str, dict[str, Any]]:
    """info.json's features: the vectors, each camera as LeRobot describes a video, then LeRobot's own."""
    features = {key: feat for key, (_, feat) in VECTOR_FEATURES.items()}
    for role in shard.inputs.roles:
        first_file = shard.videos[role].first_file
        if first_file is None:  # a shard holds at least one episode, and each placed its video
            raise ExportError(f"shard {shard.inputs.plan.name}: no {role} video was placed")
        info = probe(first_file)
        h, w = shard.camera_shapes[role]
        features[image_key(role)] = {
            "dtype": "video",
            "shape": [h, w, 3],
            "names": ["height", "width", "channels"],
            "info": {
                "video.height": h,
                "video.width": w,
                "video.codec": info.codec or shard.inputs.pieces[0][1]["videos"][role]["codec"],
                "video.pix_fmt": info.pix_fmt,
                "video.fps": shard.inputs.fps,
                "video.channels": 3,
                "has_audio": False,
                "is_depth_map": False,
            },
        }
    features.update(DEFAULT_FEATURES)
    if shard.annotates_subtasks:
        features[SUBTASK_ANNOTATION_COLUMN] = SUBTASK_ANNOTATION_FEATURE
    return features


def _info(shard: _Building, features: dict[str, dict[str, Any]]) -> dict[str, Any]:
    plan = shard.inputs.plan
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": plan.episodes[0].row["robot_type"],
        "fps": shard.inputs.fps,
        "features": features,
        "total_episodes": len(plan.episodes),
        "total_frames": shard.index,
        "total_tasks": len(shard.tasks),
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILE_SIZE_MB,
        "video_files_size_in_mb": VIDEO_FILE_SIZE_MB,
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if shard.inputs.roles else None,
        "splits": {"train": f"0:{len(plan.episodes)}"},
    }
    if shard.inputs.v21:
        info = v21_info(info, len(plan.episodes), len(shard.inputs.roles))
        info["total_tasks"] += len(shard.subtasks)  # tasks.jsonl lists the subtasks too (export/legacy.py)
    return info


def _shard_stats(shard: _Building, features: dict[str, dict[str, Any]]) -> tuple[dict[str, Any], dict[str, Any], str]:
    """stats.json (exact over the shard, masked values excluded, in LeRobot's shape and feature order),
    the per-dimension valid counts, and the quantile method."""
    stats, valid_counts, methods = {}, {}, set()
    for key in [k for k in features if k in shard.shard_stats]:
        stats[key] = shard.shard_stats[key].result()
        methods.add(shard.shard_stats[key].method())
        if STAT_MASKS.get(key):
            valid_counts[key] = stats[key]["count"]
        # LeRobot's count: the frames, shape (1,). In v2.1 one per dimension: GR00T slices every statistic
        # of the state and action, count included, by its modality.json parts.
        stats[key]["count"] = [shard.index] * (len(stats[key]["mean"]) if shard.inputs.v21 else 1)
    for role in shard.inputs.roles:
        stats[image_key(role)] = histogram_stats(shard.histograms[role].reshape(3, 256), shard.histogram_frames[role])
    stats = {key: stats[key] for key in features if key in stats}  # LeRobot's order: that of the features
    return stats, valid_counts, "tdigest" if "tdigest" in methods else "exact"


def _episode_statistics(shard: _Building, stats: dict[str, Any]) -> list[dict[str, dict[str, Any]]]:
    """Each episode's statistics, feature -> statistic -> values, in stats.json's feature order (a
    dimension with no valid value in the episode carries the shard's)."""
    out = []
    for per_feature in shard.episode_stats:
        episode: dict[str, dict[str, Any]] = {}
        for key in stats:
            values, counted = per_feature[key]
            if counted is not None:
                values = fill_unsupervised(values, counted, stats[key])
            episode[key] = {stat: values[stat] for stat in STAT_KEYS}
        out.append(episode)
    return out


def _write_episodes(shard: _Building, stats: dict[str, Any], features: dict[str, dict[str, Any]], meta: Path) -> None:
    """meta/episodes: each episode's bookkeeping, video columns and statistics."""
    (meta / "episodes" / "chunk-000").mkdir(parents=True)
    for row, per_feature in zip(shard.episode_rows, _episode_statistics(shard, stats), strict=True):
        stats_columns = {f"stats/{key}/{stat}": v for key, values in per_feature.items() for stat, v in values.items()}
        tail = {k: row.pop(k) for k in ("meta/episodes/chunk_index", "meta/episodes/file_index")}
        row.update(stats_columns)
        row.update(tail)  # LeRobot's column order: bookkeeping, videos, stats, then the episodes file
    pq.write_table(
        pa.Table.from_pylist(shard.episode_rows, schema=episodes_schema(shard.episode_rows[0], features)),
        meta / "episodes" / "chunk-000" / "file-000.parquet",
    )


def _write_meta(shard: _Building) -> None:
    meta = shard.dest / "meta"
    meta.mkdir()
    features = _features(shard)
    (meta / "info.json").write_text(json.dumps(_info(shard, features), indent=4))
    stats, valid_counts, method = _shard_stats(shard, features)
    (meta / "stats.json").write_text(json.dumps(stats, indent=4))
    if shard.inputs.v21:
        per_episode = [
            {key: {s: np.asarray(v).tolist() for s, v in values.items()} for key, values in episode.items()}
            for episode in _episode_statistics(shard, stats)
        ]
        write_v21_meta(meta, shard.tasks, shard.subtasks, shard.episode_rows, per_episode)
    else:
        write_indexed_table(shard.tasks, "task", "task_index", meta / "tasks.parquet")
        write_indexed_table(shard.subtasks, "subtask", "subtask_index", meta / "subtasks.parquet")
        _write_episodes(shard, stats, features, meta)
    subtask_column = (SUBTASK_ANNOTATION_COLUMN if shard.inputs.v21 else "subtask_index") if shard.subtasks else None
    write_modality(meta, shard.inputs.roles, subtask_column)  # GR00T's (export/groot.py)
    (meta / ACTIVESCALE_STATS).write_text(json.dumps(stats_notes(shard.index, valid_counts, method), indent=1))
    # the shard's training-window statistics, for mixture.json: a rerun that keeps the shard reads these
    write_stats(meta / WINDOW_STATS_FILE, state=shard.window_state, action=shard.window_action)


def _entry(shard: _Building) -> ShardEntry:
    plan = shard.inputs.plan
    return {
        "name": plan.name,
        "path": plan.name,
        "source": plan.source,
        "group": plan.group,
        "robot_type": plan.episodes[0].row["robot_type"],
        "embodiment_tag": embodiment_tag(plan.source),
        "episodes": len(plan.episodes),
        "frames": shard.index,
        "fps": shard.inputs.fps,
        "cameras": [image_key(r) for r in shard.inputs.roles],
        "episode_ids": [e.episode_id for e in plan.episodes],
        "clips": [list(e.span) for e in plan.episodes],  # [start, end) frames
        "clip_frames": [int(row["length"]) for row in shard.episode_rows],  # fewer than the span at a lower --fps
    }


def write_indexed_table(mapping: dict[str, int], index_name: str, column: str, path: Path) -> None:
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
