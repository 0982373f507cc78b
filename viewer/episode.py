"""One episode as the viewer needs it, read from a workspace or from an exported LeRobot shard.

Nothing here imports rerun: loading is plain pyarrow/numpy, so it can be tested and reused alone.
Both loaders return the same `Episode`, so the recording code never asks where an episode came from.
"""

import difflib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
from numpy.typing import NDArray

import schemas
from core.errors import ActivescaleError
from core.paths import PathTemplateError, confined, resolved_inside, template_file
from core.tempdirs import process_folder
from core.workspace import Workspace, split_episode_id
from schemas.arrow import list_rows
from schemas.manifest import ManifestError, ShardEntry, read_manifest, read_shard_record
from schemas.names import MIXTURE_FILE, SHARD_RECORD, image_role
from transforms.intrinsics import focal_from_fov
from transforms.window import WindowSpec


class ViewError(ActivescaleError, RuntimeError):
    """An episode that cannot be found or read for viewing; the message says what to do instead."""


@dataclass(frozen=True)
class Subtask:
    start: int  # first frame
    end: int  # exclusive
    text: str


@dataclass(frozen=True)
class Camera:
    role: str  # front | left_wrist | right_wrist
    video_path: Path
    width: int
    height: int
    intrinsics: tuple[float, float, float, float] | None  # fx, fy, cx, cy of the stored image; None = unknown
    video_frame: NDArray[np.int64]  # [T] frame of each frame-table row, counted from `video_from_s`
    video_from_s: float = 0.0  # where the episode starts inside `video_path` (a shared export file)

    def image_from_camera(self) -> NDArray[np.float64]:
        if self.intrinsics is None:
            raise ValueError(f"{self.role}: no intrinsics")
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


@dataclass
class Episode:
    """The frame table of one episode (ARCHITECTURE.md §3) plus what the catalog says about it."""

    recording_id: str
    origin: str  # where it was read from, for people
    source: str
    embodiment: str  # human | robot
    robot_type: str
    reference_frame: str
    fps: int
    task: str
    subtasks: list[Subtask]
    timestamp_ns: NDArray[np.int64]  # [T] from episode start
    state: NDArray[np.float64]  # [T, 23]
    state_mask: NDArray[np.bool_]
    action: NDArray[np.float64]
    action_mask: NDArray[np.bool_]
    camera_pose: NDArray[np.float64]  # [T, 9] pose xyzw + fov_y, fov_x
    camera_pose_valid: NDArray[np.bool_]  # [T]
    base_velocity: NDArray[np.float64]  # [T, 2] (v, ω)
    base_velocity_valid: NDArray[np.bool_]
    cameras: list[Camera]
    window_spec: WindowSpec

    @property
    def frames(self) -> int:
        return len(self.timestamp_ns)

    @property
    def reanchored(self) -> bool:
        """Whether training windows re-express poses in the anchor camera frame (human sources, §4)."""
        return self.embodiment == "human"


def _fixed(table: pa.Table, name: str, width: int, dtype: type) -> np.ndarray:
    return list_rows(table.column(name), width).astype(dtype)


def _flat(table: pa.Table, name: str, dtype: type) -> np.ndarray:
    return table.column(name).combine_chunks().to_numpy(zero_copy_only=False).astype(dtype)


def _vectors(table: pa.Table, names: dict[str, str]) -> dict[str, np.ndarray]:
    """The frame table's vectors under the workspace's names, whatever the table calls them."""
    return {
        "state": _fixed(table, names["state"], schemas.STATE_DIM, np.float64),
        "state_mask": _fixed(table, names["state_mask"], schemas.STATE_DIM, bool),
        "action": _fixed(table, names["action"], schemas.STATE_DIM, np.float64),
        "action_mask": _fixed(table, names["action_mask"], schemas.STATE_DIM, bool),
        "camera_pose": _fixed(table, names["camera_pose"], schemas.CAMERA_POSE_DIM, np.float64),
        "camera_pose_valid": _flat(table, names["camera_pose_valid"], bool),
        "base_velocity": _fixed(table, names["base_velocity"], 2, np.float64),
        "base_velocity_valid": _flat(table, names["base_velocity_valid"], bool),
    }


def _check_consecutive(frame_index: np.ndarray, where: str) -> None:
    if not np.array_equal(frame_index, np.arange(len(frame_index))):
        raise ViewError(
            f"{where}: frame_index is not 0, 1, 2, … (the frame table is damaged; re-ingest or re-export it)"
        )


# -- workspace -------------------------------------------------------------------------------------


def _unknown_episode(episode_id: str, ws: Workspace, known: list[str]) -> ViewError:
    if not known:
        return ViewError(
            f"no episodes in workspace {ws.uri} ({ws.episodes_path} is missing or empty): "
            "run `activescale ingest` first"
        )
    close = difflib.get_close_matches(episode_id, known, n=3, cutoff=0.5)
    shown = ", ".join(close or known[:5])
    return ViewError(
        f"unknown episode {episode_id!r} in workspace {ws.uri} "
        f"({'did you mean' if close else 'it has e.g.'}: {shown}); "
        f"list all {len(known)} with: activescale view --list --workspace {ws.uri}"
    )


def list_workspace(workspace: Workspace) -> str:
    """One line per catalog episode: the id to pass to `view`, and what it holds."""
    rows = workspace.episodes().select(["episode_id", "embodiment", "frame_count", "fps", "cameras"]).to_pylist()
    if not rows:
        return f"no episodes in workspace {workspace.uri} (run `activescale ingest` first)"
    lines = [f"{len(rows)} episode(s) in workspace {workspace.uri}:"]
    for r in rows:
        cams = ",".join(c["role"] for c in r["cameras"])
        lines.append(
            f"  {r['episode_id']}  {r['embodiment']}, {r['frame_count']} frames at {r['fps']} fps, cameras {cams}"
        )
    return "\n".join(lines)


def list_export(export: str | Path) -> str:
    """One line per exported episode: the --shard and --episode to pass to `view`, and its source id."""
    export = Path(export)
    shards = [export] if (export / "meta" / "info.json").exists() else [export / name for name in _shards_in(export)]
    if not shards:
        return f"no shards in {export} (a folder written by `activescale export lerobot`, or one of its shards)"
    lone = shards == [export]  # DIR is a shard itself: --episode alone selects
    lines = []
    for root in shards:
        entry = _shard_entry(root)
        ids = entry.get("episode_ids") or []
        info = _read_json(confined(root, "meta/info.json", root.name)) or {}
        episodes = _shard_episodes(root, info, ["episode_index", "length"]).to_pylist()
        lines.append(f"shard {root.name} ({entry.get('group', '?')}): {len(episodes)} episode(s)")
        for e in episodes:
            i = e["episode_index"]
            where = f"--episode {i}" if lone else f"--shard {root.name} --episode {i}"
            lines.append(f"  {where}  {ids[i] if i < len(ids) else ''}  {e['length']} frames")
    return "\n".join(lines)


def _local_video(workspace: Workspace, relpath: str) -> Path:
    """The mp4 as a local file (Rerun reads it when the recording is written): the workspace's own file,
    or for a workspace elsewhere a download kept until this process ends."""
    if workspace.is_local:
        return workspace.path(relpath)
    dest = process_folder("view-downloads", "activescale-view-") / relpath
    dest.parent.mkdir(parents=True, exist_ok=True)
    return workspace.storage.download(relpath, dest)


def load_workspace_episode(workspace: Workspace, episode_id: str) -> Episode:
    """An ingested episode: its catalog row, its frame table and its media files."""
    split_episode_id(episode_id)  # a malformed id is a WorkspaceError before any file is read
    catalog = workspace.episodes()
    rows = catalog.filter(pc.equal(catalog["episode_id"], episode_id)).to_pylist()
    if not rows:
        raise _unknown_episode(episode_id, workspace, catalog.column("episode_id").to_pylist())
    ep = rows[0]
    frames_path = workspace.join(ep["frames_path"])
    if not workspace.exists(ep["frames_path"]):
        raise ViewError(f"{episode_id}: frame table missing: {frames_path} (re-ingest with --force)")
    placed = [c for c in ep["cameras"] if c["media_path"]]  # catalog-only streams have no media in the workspace
    roles = [c["role"] for c in placed]
    columns = [
        "frame_index", "timestamp", "state", "state_mask", "action", "action_mask", "camera_pose",
        "camera_pose_valid", "base_velocity", "base_velocity_valid", *(f"{r}.video_frame" for r in roles),
    ]  # fmt: skip
    table = workspace.read_table(ep["frames_path"], columns=columns)
    if table.num_rows != ep["frame_count"]:
        raise ViewError(
            f"{episode_id}: {frames_path} has {table.num_rows} rows, the catalog says {ep['frame_count']} frames"
        )
    _check_consecutive(_flat(table, "frame_index", np.int64), str(frames_path))
    cameras = []
    for cam in placed:
        if not workspace.exists(cam["media_path"]):
            raise ViewError(
                f"{episode_id}: {cam['role']} video missing: {workspace.join(cam['media_path'])} "
                "(re-ingest with --force)"
            )
        video = _local_video(workspace, cam["media_path"])
        intrinsics = tuple(float(cam[k]) for k in ("fx", "fy", "cx", "cy")) if cam["fx"] else None
        video_frame = table.column(f"{cam['role']}.video_frame").combine_chunks()
        if video_frame.null_count:
            raise ViewError(f"{episode_id}: {cam['role']}.video_frame has {video_frame.null_count} empty rows")
        cameras.append(
            Camera(
                cam["role"],
                video,
                int(cam["width"]),
                int(cam["height"]),
                intrinsics,
                video_frame.to_numpy().astype(np.int64),
            )
        )
    return Episode(
        recording_id=episode_id,
        origin=f"workspace {workspace.uri}",
        source=ep["source"],
        embodiment=ep["embodiment"],
        robot_type=ep["robot_type"] or "",
        reference_frame=ep["reference_frame"] or "",
        fps=int(ep["fps"]),
        task=ep["task"] or "",
        subtasks=[Subtask(int(s["start"]), int(s["end"]), s["text"] or "") for s in ep["subtasks"] or []],
        timestamp_ns=_flat(table, "timestamp", np.int64),
        cameras=_ordered(cameras),
        window_spec=WindowSpec(),
        **_vectors(table, {k: k for k in _VECTOR_NAMES}),
    )


_VECTOR_NAMES = (
    "state",
    "state_mask",
    "action",
    "action_mask",
    "camera_pose",
    "camera_pose_valid",
    "base_velocity",
    "base_velocity_valid",
)


def _ordered(cameras: list[Camera]) -> list[Camera]:
    rank = {role: i for i, role in enumerate(schemas.CAMERA_ROLES)}
    return sorted(cameras, key=lambda c: rank.get(c.role, len(rank)))


# -- export ----------------------------------------------------------------------------------------

# workspace frame-table name -> LeRobot feature name of an export
_EXPORT_VECTORS = {column: schemas.EXPORT_FEATURES[column] for column in _VECTOR_NAMES}


def _shard_dir(export: Path, shard: str | None) -> Path:
    if shard is None:
        if (export / "meta" / "info.json").exists():
            return export  # DIR is a shard itself
        raise ViewError(
            f"{export}: a mixture folder; name one of its shards with --shard "
            f"({', '.join(_shards_in(export)) or 'none found'})"
        )
    if "/" in shard or shard in ("", ".", ".."):
        raise ViewError(f"--shard wants a shard folder name such as amp-0000, got {shard!r}")
    path = confined(export, shard, f"--shard in {export}")  # a shard folder linked to elsewhere is refused
    if not (path / "meta" / "info.json").exists():
        raise ViewError(f"no shard {shard!r} in {export}; shards there: {', '.join(_shards_in(export)) or 'none'}")
    return path


def _shards_in(export: Path) -> list[str]:
    """The shard folders of an export (links that lead out of it left out)."""
    if not export.is_dir():
        return []
    base = export.resolve()
    return sorted(
        p.name for p in export.iterdir() if (p / "meta" / "info.json").exists() and p.resolve().is_relative_to(base)
    )


def _shard_file(root: Path, info: dict, key: str, **fields) -> Path:
    """`info[key]` (data_path or video_path) filled in, as a file inside the shard folder: a template
    naming other fields, attributes, indices or wide formats, or a result outside `root`, is refused."""
    what = f"{root / 'meta' / 'info.json'} {key}"
    template = info.get(key)
    if not isinstance(template, str):
        raise ViewError(f"{what}: missing or not a string")
    try:
        return template_file(root, template, what, **fields)
    except PathTemplateError as exc:
        raise ViewError(str(exc)) from exc


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except ValueError as exc:
        raise ViewError(f"{path}: not valid JSON: {exc}") from exc


def _jsonl(path: Path) -> list[dict]:
    """The objects of a JSON-lines file (blank lines skipped)."""
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except ValueError as exc:
        raise ViewError(f"{path}: not valid JSON lines: {exc}") from exc


def _window_spec(manifest: Path) -> WindowSpec:
    """The window the export was made for (mixture.json), so the view shows what the trainer sees; the
    default where the shard has no manifest beside it."""
    if not manifest.exists():
        return WindowSpec()
    try:
        window = read_manifest(manifest)["window"]
    except ManifestError as exc:
        raise ViewError(str(exc)) from exc
    return WindowSpec(tuple(int(o) for o in window["history_offsets"]), int(window["chunk_length"]))


def _shard_entry(root: Path) -> ShardEntry | dict[str, object]:
    """The manifest entry the shard's record holds ({} without one): its source, group, episode ids."""
    try:
        record = read_shard_record(confined(root, SHARD_RECORD, root.name))
    except ManifestError as exc:
        raise ViewError(str(exc)) from exc
    return (record or {}).get("shard") or {}


def _spans(subtask_index: np.ndarray, text_of: dict[int, str]) -> list[Subtask]:
    """Runs of equal subtask index ≥ 0 → spans (the export keeps indices per frame, not spans)."""
    if len(subtask_index) == 0:
        return []
    change = np.flatnonzero(np.diff(subtask_index)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(subtask_index)]])
    return [
        Subtask(int(s), int(e), text_of.get(int(subtask_index[s]), f"subtask {int(subtask_index[s])}"))
        for s, e in zip(starts, ends)
        if subtask_index[s] >= 0
    ]


def _front_intrinsics(
    camera_pose: np.ndarray, valid: np.ndarray, width: int, height: int
) -> tuple[float, float, float, float] | None:
    """Pinhole from the stored fov (export keeps no intrinsics): fx = focal_from_fov(W, fov_x), principal
    point at the image centre. Unknown when no frame has a valid camera pose (fov is masked with it)."""
    rows = np.flatnonzero(valid)
    if not len(rows):
        return None
    fov_y, fov_x = camera_pose[rows[0], 7], camera_pose[rows[0], 8]
    if not (0 < fov_x < math.pi and 0 < fov_y < math.pi):
        return None
    return (focal_from_fov(width, fov_x), focal_from_fov(height, fov_y), width / 2, height / 2)


def _exported_recording_id(shard: str, episode_index: int, record: dict, frames: int) -> str:
    """The source episode id the shard record lists; `@start-end` (source frames) when only a clip of
    it was exported, so two clips of one episode are two recordings. Without a record: `<shard>/<index>`."""
    ids, clips = record.get("episode_ids") or [], record.get("clips") or []
    if episode_index >= len(ids):
        return f"{shard}/{episode_index}"
    if episode_index < len(clips):
        start, end = clips[episode_index]
        if start != 0 or end - start != frames:  # a clip, or a lower --fps: not the workspace's recording
            return f"{ids[episode_index]}@{start}-{end}"
    return ids[episode_index]


def _is_v21(info: dict) -> bool:
    """A LeRobot v2.x shard (`export lerobot --format v2.1`): meta/episodes.jsonl, a file per episode."""
    return str(info.get("codebase_version", "")).startswith("v2")


def _shard_episodes(root: Path, info: dict, columns: list[str] | None = None) -> pa.Table:
    """The shard's episode rows (`columns` only): v3.0's meta/episodes parquet files, or v2.1's
    meta/episodes.jsonl."""
    if _is_v21(info):
        path = confined(root, "meta/episodes.jsonl", root.name)
        if not path.exists():
            raise ViewError(f"{root}: no meta/episodes.jsonl (not a LeRobot v2.1 shard?)")
        try:
            rows = pa.Table.from_pylist(_jsonl(path))
            return rows if columns is None else rows.select(columns)
        except (KeyError, pa.ArrowException) as exc:
            raise ViewError(f"{path}: not LeRobot episode lines: {exc}") from exc
    meta_files = [
        resolved_inside(root, p, f"{root.name} meta/episodes")
        for p in sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    ]
    if not meta_files:
        raise ViewError(f"{root}: no meta/episodes/*.parquet (not a LeRobot v3.0 shard?)")
    return pa.concat_tables([pq.read_table(p, columns=columns) for p in meta_files], promote_options="default")


def _episode_meta(root: Path, info: dict, episode_index: int) -> dict[str, object]:
    """The episode's row of meta/episodes (v2.1: its episodes.jsonl line, with its `episode_chunk`)."""
    episodes = _shard_episodes(root, info)
    match = episodes.filter(pc.equal(episodes["episode_index"], episode_index)).to_pylist()
    if not match:
        count = episodes.num_rows
        raise ViewError(
            f"{root.name}: no episode {episode_index}; the shard has episodes 0..{count - 1}"
            if count
            else f"{root.name}: the shard has no episodes"
        )
    if _is_v21(info):
        return {**match[0], "episode_chunk": episode_index // int(info.get("chunks_size") or 1000)}
    return match[0]


def _file_fields(info: dict, meta: dict, prefix: str) -> dict[str, object]:
    """What the shard's path templates are filled with: v3.0's `<prefix>/chunk_index` and `file_index`
    (prefix `data` or `videos/<key>`), v2.1's episode chunk and index."""
    if _is_v21(info):
        return {"episode_chunk": meta["episode_chunk"], "episode_index": meta["episode_index"]}
    return {"chunk_index": meta[f"{prefix}/chunk_index"], "file_index": meta[f"{prefix}/file_index"]}


def _episode_rows(root: Path, info: dict, meta: dict, episode_index: int) -> pa.Table:
    """The episode's data rows, in frame order, checked against meta/episodes."""
    data_path = _shard_file(root, info, "data_path", **_file_fields(info, meta, "data"))
    table = pq.read_table(data_path, filters=[("episode_index", "=", episode_index)])
    table = table.sort_by("frame_index")
    if table.num_rows != meta["length"]:
        raise ViewError(
            f"{data_path}: episode {episode_index} has {table.num_rows} rows, meta/episodes says {meta['length']}"
        )
    _check_consecutive(_flat(table, "frame_index", np.int64), f"{data_path} episode {episode_index}")
    return table


def _subtask_names(root: Path, info: dict) -> dict[int, str]:
    """What subtask_index indexes: meta/subtasks.parquet (v3.0) or meta/subtasks.jsonl (v2.1)."""
    if _is_v21(info):
        lines = confined(root, "meta/subtasks.jsonl", root.name)
        if not lines.exists():
            return {}
        try:
            return {int(r["subtask_index"]): str(r["subtask"]) for r in _jsonl(lines)}
        except (ValueError, KeyError, TypeError) as exc:
            raise ViewError(f"{lines}: not subtask lines ({{subtask_index, subtask}}): {exc}") from exc
    subtasks_file = confined(root, "meta/subtasks.parquet", root.name)
    if not subtasks_file.exists():
        return {}
    names = pq.read_table(subtasks_file).to_pydict()
    return dict(zip(names["subtask_index"], names["subtask"]))


def _exported_cameras(
    root: Path, info: dict, meta: dict, episode_index: int, vectors: dict[str, np.ndarray], n: int
) -> list[Camera]:
    """Each camera feature of the shard: the episode's span of its video file; the front camera's
    pinhole from the stored fov."""
    cameras = []
    for key, feature in info["features"].items():
        role = image_role(key)
        if feature.get("dtype") != "video" or role is None:
            continue
        video = _shard_file(root, info, "video_path", video_key=key, **_file_fields(info, meta, f"videos/{key}"))
        if not video.exists():
            raise ViewError(f"{root.name} episode {episode_index}: {role} video missing: {video}")
        height, width = int(feature["shape"][0]), int(feature["shape"][1])
        intrinsics = (
            _front_intrinsics(vectors["camera_pose"], vectors["camera_pose_valid"], width, height)
            if role == "front"
            else None
        )
        from_s = 0.0 if _is_v21(info) else float(meta[f"videos/{key}/from_timestamp"])  # v2.1: a file per episode
        cameras.append(Camera(role, video, width, height, intrinsics, np.arange(n, dtype=np.int64), from_s))
    return _ordered(cameras)


def load_exported_episode(export: str | Path, shard: str | None, episode_index: int) -> Episode:
    """Episode `episode_index` of a LeRobot v3.0 or v2.1 shard written by `activescale export lerobot`.

    `export` is the mixture folder (`export/<name>/`, holding mixture.json) and `shard` one of its
    shard folders; or `export` is a shard folder and `shard` is None.
    """
    export = Path(export)
    if not export.exists():
        raise ViewError(f"export folder not found: {export}")
    root = _shard_dir(export, shard)
    info = _read_json(confined(root, "meta/info.json", root.name)) or {}
    record = _shard_entry(root)
    window_spec = _window_spec(root.parent / MIXTURE_FILE)
    fps = int(info["fps"])
    meta = _episode_meta(root, info, episode_index)
    table = _episode_rows(root, info, meta, episode_index)
    frame_index = _flat(table, "frame_index", np.int64)
    vectors = _vectors(table, _EXPORT_VECTORS)
    n = table.num_rows
    group = record.get("group") or ("human" if (info.get("robot_type") or "").startswith("human") else "robot")
    source = record.get("source") or root.name.rsplit("-", 1)[0]
    return Episode(
        recording_id=_exported_recording_id(root.name, episode_index, record, n),
        origin=f"export {root} episode {episode_index}",
        source=source,
        embodiment=group,
        robot_type=info.get("robot_type") or "",
        reference_frame=f"the {source} shard's stored frame",  # the export keeps poses as ingested (§3), not its name
        fps=fps,
        task=(meta.get("tasks") or [""])[0],
        subtasks=_spans(_flat(table, "subtask_index", np.int64), _subtask_names(root, info)),
        # LeRobot's timestamp is frame_index / fps by definition; computed in integers, not read back from float32.
        timestamp_ns=(frame_index * 1_000_000_000) // fps,
        cameras=_exported_cameras(root, info, meta, episode_index, vectors, n),
        window_spec=window_spec,
        **vectors,
    )
