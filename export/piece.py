"""The export stage: one episode's *piece*, what the shard writer merges (any executor runs it).

`export_episode` is a plain function of an `EpisodeExportJob`: the episode's rows for the shard, the
re-encode it needs (a clip, `--resize`, `--fps`; nothing otherwise), its image histograms and its
training-window statistics. It writes the piece under `<out>/<name>/.pieces/`, whole or not at all,
so a killed export rerun redoes only the episodes without one.
"""

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from numpy.typing import NDArray

import schemas
from core.storage import Storage
from core.video import VideoError, media_facts, probe
from core.workspace import Workspace
from export.errors import EpisodeExportError, ExportError
from export.features import (
    ACTION,
    ACTION_VALID,
    STAT_MASKS,
    STATE,
    STATE_VALID,
    VECTOR_FEATURES,
    WINDOW_STATS_FILE,
    vector_width,
)
from export.integrity import check_finite_columns, workspace_media
from export.plan import ExportEpisode
from export.stats import add_windows, window_arrays
from export.videos import reencode, workspace_video_facts
from schemas.arrow import fixed_list, list_rows
from transforms.sketch import StreamingStats, write_stats

PIECE_RECORD = "piece.json"  # in a piece's folder, written last: the piece is complete


# One camera of a piece: where its mp4 is ("in": "workspace", the workspace's media path, or "piece",
# a file of the piece) and the facts the shard writer needs of it ("in" is a keyword: functional form).
PieceVideo = TypedDict(
    "PieceVideo",
    {
        "file": str,
        "in": str,
        "shape": list[int],  # height, width
        "codec": str,
        "timestamps_on_grid": bool,
        "image_histogram": list[int],
        "image_histogram_frames": int,
        "media_bytes": int | None,  # size and sha256 of the file when measured (None: not recorded)
        "media_sha256": str | None,
    },
)


def _video_entry(file: str, where: str, shape: tuple[int, ...], codec: str, facts: dict[str, Any]) -> PieceVideo:
    return {
        "file": file,
        "in": where,
        "shape": list(shape),
        "codec": codec,
        "timestamps_on_grid": facts["timestamps_on_grid"],
        "image_histogram": facts["image_histogram"],
        "image_histogram_frames": facts["image_histogram_frames"],
        "media_bytes": facts.get("media_bytes"),
        "media_sha256": facts.get("media_sha256"),
    }


class Piece(TypedDict):
    """`piece.json`: what `export_episode` returns and the shard writer reads."""

    episode_id: str
    frames: int
    clip: list[int]  # [start, end) source frames
    videos: dict[str, PieceVideo]  # camera role -> its video


@dataclass(frozen=True)
class EpisodeExportJob:
    """One episode of one shard for `export_episode`; plain data, so executors can ship it anywhere."""

    workspace: str  # a path or URI another process re-opens (Workspace.location)
    episode: ExportEpisode  # the catalog row, and its clip when exporting a selection
    shard: str
    position: int  # its episode_index in the shard
    roles: tuple[str, ...]
    fps: int
    resize: tuple[int, int] | None
    out: str  # the export's storage (a path or URI)
    piece: str  # the piece's folder, relative to `out`

    @property
    def episode_id(self) -> str:
        return self.episode.episode_id

    def describe(self) -> str:
        return f"episode {self.episode_id} (shard {self.shard})"


def export_episode(job: EpisodeExportJob) -> Piece:
    """The stage: write the episode's piece (rows, re-encoded videos if any, window values) and
    return its record. A piece is written whole or not at all, and one already there is reused."""
    out = Storage.at(job.out)
    record = f"{job.piece}/{PIECE_RECORD}"
    if out.exists(record):  # this episode finished in an earlier, interrupted run
        piece: Piece = json.loads(out.read_text(record))
        return piece
    try:
        with out.staged_dir(job.piece) as tmp:
            piece = _episode_piece(Workspace(job.workspace), job, tmp)
    except (ExportError, VideoError, OSError, pa.ArrowException) as exc:
        message = str(exc) if job.episode_id in str(exc) else f"{job.episode_id}: {exc}"
        raise EpisodeExportError(message, path=job.episode.row["frames_path"], episode=job.episode_id) from exc
    # The record comes last, on its own: on an object store the folder's files appear one by one, so
    # only a record written after all of them proves the piece complete.
    out.write_text(json.dumps(piece), record)
    return piece


def _episode_table(ws: Workspace, episode: ExportEpisode, fps: int) -> tuple[pa.Table, int, int, int]:
    """The rows of one exported episode: its clip, every `step`-th frame for a lower `fps`.

    Returns (table, clip start, clip end, step); the table's frame_index is the source's.
    """
    ep = episode.row
    table = ws.read_table(ep["frames_path"])
    total = table.num_rows
    if total != ep["frame_count"]:
        raise ExportError(f"{ep['episode_id']}: frame table has {total} rows, catalog says {ep['frame_count']}")
    start, end = episode.clip or (0, total)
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
    action: NDArray[Any], action_mask: NDArray[Any], state: NDArray[Any], state_mask: NDArray[Any], dims: list[int]
) -> tuple[NDArray[Any], NDArray[Any]]:
    """Recompute the "state at the next frame" action dims on the kept frames (after an fps change)."""
    if not dims:
        return action, action_mask
    action, action_mask = action.copy(), action_mask.copy()
    nxt = np.concatenate([np.arange(1, len(state)), [len(state) - 1]])
    action[:, dims] = state[nxt][:, dims]
    action_mask[:, dims] = state_mask[nxt][:, dims]
    return action, action_mask


def _episode_columns(ws: Workspace, episode: ExportEpisode, fps: int) -> tuple[dict[str, NDArray[Any]], int, int, int]:
    """The episode's feature columns as exported (clip, every `step`-th frame, next-frame actions
    recomputed on the kept frames); returns (columns, clip start, clip end, step)."""
    ep = episode.row
    frames, clip_start, clip_end, step = _episode_table(ws, episode, fps)
    if not np.array_equal(list_rows(frames.column("frame_index")), np.arange(clip_start, clip_end, step)):
        raise ExportError(f"{ep['episode_id']}: frame_index is not consecutive from 0")
    cols = {}
    for key, (src, feat) in VECTOR_FEATURES.items():
        cols[key] = list_rows(frames.column(src), vector_width(feat)).astype(np.dtype(feat["dtype"]))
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


def arrow_table(cols: dict[str, NDArray[Any]]) -> pa.Table:
    """Columns as a table: [N, D] values as fixed-size lists of their own dtype, [N] as they are."""
    return pa.table({key: fixed_list(arr, arr.dtype) if arr.ndim == 2 else pa.array(arr) for key, arr in cols.items()})


def _episode_piece(ws: Workspace, job: EpisodeExportJob, tmp: Path) -> Piece:
    ep = job.episode.row
    cols, clip_start, clip_end, step = _episode_columns(ws, job.episode, job.fps)
    n = len(cols[STATE])
    spans = len(ep["subtasks"] or [])
    if cols["subtask_index"].max(initial=-1) >= spans:
        raise ExportError(
            f"{ep['episode_id']}: subtask_index {cols['subtask_index'].max()} but the episode has {spans} subtasks"
        )
    # An internal file read once by the shard writer: no dictionary pages or statistics (float columns
    # would only pay for them), no compression.
    pq.write_table(
        arrow_table(cols), tmp / "data.parquet", compression="none", use_dictionary=False, write_statistics=False
    )
    # The episode's training-window statistics, as mergeable sketches: a piece's size does not grow
    # with the K windows each frame is in, and the shard writer holds no window values.
    window_state, window_action = StreamingStats(schemas.STATE_DIM), StreamingStats(schemas.STATE_DIM)
    add_windows(window_state, window_action, window_arrays(cols, ep["embodiment"] == "human"))
    write_stats(tmp / WINDOW_STATS_FILE, state=window_state, action=window_action)
    whole = (clip_start, clip_end) == (0, ep["frame_count"]) and step == 1
    cams = {c["role"]: c for c in ep["cameras"]}
    videos = {
        role: _piece_video(ws, job, cams[role], tmp, n, whole, (clip_start, clip_end, step)) for role in job.roles
    }
    return {"episode_id": ep["episode_id"], "frames": n, "clip": [clip_start, clip_end], "videos": videos}


def _piece_video(
    ws: Workspace,
    job: EpisodeExportJob,
    cam: dict[str, Any],
    tmp: Path,
    n: int,
    whole: bool,
    frames: tuple[int, int, int],
) -> PieceVideo:
    """One camera of the piece: the workspace's mp4 as it is where it fits, else re-encoded into the
    piece (`frames`: clip start, clip end, step)."""
    episode_id = job.episode_id
    if not ws.exists(cam["media_path"]):
        raise ExportError(f"{episode_id}: media file missing: {ws.join(cam['media_path'])}")
    if ws.storage.is_local:  # a link out of the workspace would ship (or link) a file from elsewhere
        workspace_media(ws.storage.local_root, ws.storage.local_root / cam["media_path"], episode_id)
    native = (cam["height"], cam["width"])
    shape = tuple(job.resize) if job.resize else native
    if whole and shape == native:  # used as it is: nothing decoded when ingest measured it
        return _video_entry(
            cam["media_path"], "workspace", shape, cam["codec"], workspace_video_facts(ws, cam, n, job.fps)
        )
    # a clip, a new size or a lower fps: the one re-encode, of just the frames kept
    start, end, step = frames
    with ws.local_path(cam["media_path"]) as media:
        out = reencode(media, start, end, shape, job.fps, cam["codec"], tmp / f"{cam['role']}.mp4", step)
    facts = media_facts(out, n, job.fps)
    if facts["frame_count"] != n:
        raise ExportError(f"{ws.join(cam['media_path'])}: re-encoded {facts['frame_count']} frames for {n} rows")
    return _video_entry(out.name, "piece", shape, probe(out).codec, facts)
