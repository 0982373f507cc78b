"""An `Episode` as one Rerun recording: every per-frame quantity sent as columns, videos by reference.

Entity tree (`frame` = sequence timeline of frame indices, `time` = duration from episode start):

    episode                           TextDocument: what the episode is (static)
    world                             the episode's reference frame (robots: z up)
      cameras/front                   Transform3D per frame (camera_pose) + Pinhole (static)
        video                         AssetVideo (static) + VideoFrameReference per frame
      left_ee, right_ee               Transform3D per frame + TransformAxes3D (length 0 where masked)
        gripper                       LineStrips3D per frame: the opening drawn as two fingers
      trajectories/<block>            LineStrips3D (static): the whole path, broken where masked
    cameras/<role>[/video]            a camera without a pose in the world (wrists; front without pose)
    plots/state|action/<block>/<f>    Scalars per unmasked frame, one entity per 23-D dimension
    plots/base_velocity/v|omega       Scalars where base_velocity_valid
    text/task, text/subtasks          TextLog
    window/…                          with --window: one training window at frame t (static)

Masked values are never sent: a series gets rows only where its mask is true, a pose only where its
block is fully valid. Video frames are referenced by the mp4's own timestamps (read by rerun from
the file), never decoded here.
"""

from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

import schemas
from transforms.window import WindowIndex, Windows, gather_windows, window_index
from viewer.episode import Camera, Episode, ViewError

APPLICATION_ID = "activescale"
FRAME_TIMELINE = "frame"
TIME_TIMELINE = "time"

AXIS_LENGTH = 0.05  # m: end-effector and camera axes
IMAGE_PLANE_DISTANCE = 0.12  # m: depth of the camera frustum in the 3D view
# The gripper is drawn schematically in its end-effector frame: fingertips apart along y by
# opening × GRIPPER_WIDTH, fingers along z. Sources differ in their flange axes; this shows the
# opening over time, not the hardware's geometry.
GRIPPER_WIDTH = 0.08
FINGER_LENGTH = 0.04
TRAJECTORY_RADIUS = 0.002

HAND_BLOCKS = {"left_ee": schemas.LEFT_EE_SLICE, "right_ee": schemas.RIGHT_EE_SLICE}
POSE_BLOCKS = {**HAND_BLOCKS, "camera": schemas.CAMERA_SLICE}
GRIPPERS = {"left_ee": schemas.LEFT_GRIPPER, "right_ee": schemas.RIGHT_GRIPPER}
BLOCK_COLORS = {"left_ee": (230, 85, 60), "right_ee": (60, 125, 230), "camera": (235, 185, 40)}
FIELD_COLORS = {
    "x": (228, 26, 28), "y": (77, 175, 74), "z": (55, 126, 184),
    "qx": (255, 127, 0), "qy": (152, 78, 163), "qz": (166, 86, 40), "qw": (110, 110, 110),
    "opening": (228, 26, 28), "v": (55, 126, 184), "omega": (255, 127, 0),
}  # fmt: skip
SERIES_GROUPS = (  # one time-series view each: (name, the state/action blocks it plots)
    ("left end effector", ("left_ee",)),
    ("right end effector", ("right_ee",)),
    ("camera", ("camera",)),
    ("grippers", ("left_gripper", "right_gripper")),
)


def series_path(kind: str, name: str) -> str:
    """`state`, `left_ee.x` → `plots/state/left_ee/x` (one entity per dimension, so masks are per series)."""
    block, field_name = name.split(".", 1)
    return f"plots/{kind}/{block}/{field_name}"


def camera_path(ep: Episode, cam: Camera) -> str:
    """The active/head camera lives in the world when the episode has its pose; the others beside it."""
    if cam.role == "front" and ep.camera_pose_valid.any():
        return "world/cameras/front"
    return f"cameras/{cam.role}"


@dataclass
class Logged:
    """What was logged, for the blueprint (views are made only for what has data)."""

    camera_paths: dict[str, str] = field(default_factory=dict)  # role -> entity path
    series_blocks: set[str] = field(default_factory=set)  # blocks with at least one unmasked value
    base_velocity: bool = False
    video_pts_ns: dict[str, NDArray[np.int64]] = field(default_factory=dict)  # role -> [T] pts of each row's frame
    window_history: list[str] = field(default_factory=list)  # history camera entities logged
    window_frame: int | None = None


class _Timeline:
    """The `frame` and `time` index columns of any subset of frame-table rows."""

    def __init__(self, ep: Episode) -> None:
        self._time = ep.timestamp_ns.astype("timedelta64[ns]")
        self.all_rows = np.arange(ep.frames)
        self._all = self._columns(self.all_rows)

    def _columns(self, rows: NDArray[np.int64]) -> list[rr.TimeColumn]:
        return [rr.TimeColumn(FRAME_TIMELINE, sequence=rows), rr.TimeColumn(TIME_TIMELINE, duration=self._time[rows])]

    def at(self, rows: NDArray[np.int64] | None = None) -> list[rr.TimeColumn]:
        return self._all if rows is None else self._columns(np.asarray(rows, dtype=np.int64))


def _strips(points: NDArray[np.float64], lengths: NDArray[np.int64]) -> pa.Array:
    """Line strips as the Arrow array rerun stores (its own converter loops in Python per strip)."""
    dtype = rr.components.LineStrip3DBatch._ARROW_DATATYPE
    values = pa.array(np.ascontiguousarray(points, dtype=np.float32).reshape(-1))
    inner = pa.FixedSizeListArray.from_arrays(values, type=dtype.value_type)
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
    return pa.ListArray.from_arrays(offsets, inner, type=dtype)


def _video_asset(path) -> rr.AssetVideo:
    """The mp4 as one blob, read straight into an Arrow buffer: `AssetVideo(path=)` copies the bytes
    through Python and numpy first (≈20× the CPU; it matters for minutes of three cameras)."""
    with pa.OSFile(str(path)) as f:
        data = f.read_buffer()
    content = pa.Array.from_buffers(pa.uint8(), data.size, [None, data])
    blob = pa.ListArray.from_arrays(
        pa.array([0, data.size], pa.int32()), content, type=rr.components.BlobBatch._ARROW_DATATYPE
    )
    return rr.AssetVideo(contents=blob, media_type=rr.components.MediaType.guess_from_path(path))


def _runs(valid: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) of every run of True."""
    edges = np.diff(np.concatenate([[0], valid.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def _path_strips(positions: NDArray[np.float64], valid: NDArray[np.bool_]) -> pa.Array | None:
    """A trajectory broken where it is masked (a line across a gap would invent motion)."""
    runs = [(s, e) for s, e in _runs(valid) if e - s >= 2]
    if not runs:
        return None
    return _strips(np.concatenate([positions[s:e] for s, e in runs]), np.array([e - s for s, e in runs]))


# -- the episode -------------------------------------------------------------------------------------


def log_episode(rec: rr.RecordingStream, ep: Episode, window_at: int | None = None) -> Logged:
    logged = Logged()
    timeline = _Timeline(ep)
    rec.log("episode", rr.TextDocument(_episode_markdown(ep), media_type=rr.MediaType.MARKDOWN), static=True)
    if ep.embodiment == "robot":  # robot frames are z-up (ARCHITECTURE.md §2.2); human SLAM worlds vary
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_hands(rec, ep, timeline)
    for cam in ep.cameras:
        _log_camera(rec, ep, cam, timeline, logged)
    _log_series(rec, ep, timeline, logged)
    _log_text(rec, ep, timeline)
    if window_at is not None:
        _log_window(rec, ep, window_at, timeline, logged)
    return logged


def _log_hands(rec: rr.RecordingStream, ep: Episode, timeline: _Timeline) -> None:
    for block, dims in HAND_BLOCKS.items():
        valid = ep.state_mask[:, dims].all(axis=1)
        if not valid.any():
            continue  # e.g. a one-armed robot: nothing to draw, not a pose at the origin
        rows = np.flatnonzero(valid)
        pose = ep.state[rows, dims]
        path = f"world/{block}"
        rec.send_columns(
            path,
            indexes=timeline.at(rows),
            columns=rr.Transform3D.columns(translation=pose[:, :3], quaternion=pose[:, 3:7]),
        )
        if valid.all():
            rec.log(path, rr.TransformAxes3D(AXIS_LENGTH), static=True)
        else:  # the transform holds its last valid value; zero-length axes hide it while masked
            rec.send_columns(
                path,
                indexes=timeline.at(),
                columns=rr.TransformAxes3D.columns(axis_length=np.where(valid, AXIS_LENGTH, 0.0)),
            )
        _log_trajectory(rec, block, ep.state[:, dims][:, :3], valid)
        _log_gripper(rec, ep, block, timeline)
    camera_valid = ep.camera_pose_valid
    if camera_valid.any():
        _log_trajectory(rec, "camera", ep.camera_pose[:, :3], camera_valid)


def _log_trajectory(
    rec: rr.RecordingStream, block: str, positions: NDArray[np.float64], valid: NDArray[np.bool_], path: str = ""
) -> None:
    """A block's path as static line strips, broken where masked (at `path`, default its trajectory)."""
    strips = _path_strips(positions, valid)
    if strips is not None:
        rec.log(
            path or f"world/trajectories/{block}",
            rr.LineStrips3D(strips, colors=[BLOCK_COLORS[block]], radii=[TRAJECTORY_RADIUS]),
            static=True,
        )


def _log_gripper(rec: rr.RecordingStream, ep: Episode, block: str, timeline: _Timeline) -> None:
    dim = GRIPPERS[block]
    valid = ep.state_mask[:, dim]
    if not valid.any():
        return  # human hands: no gripper
    half = 0.5 * GRIPPER_WIDTH * np.clip(ep.state[valid, dim], 0.0, 1.0)
    zeros = np.zeros_like(half)
    # One U-shaped strip per frame: fingertip, finger base, other finger base, other fingertip.
    fingers = np.stack(
        [
            np.stack([zeros, half, np.full_like(half, FINGER_LENGTH)], axis=-1),
            np.stack([zeros, half, zeros], axis=-1),
            np.stack([zeros, -half, zeros], axis=-1),
            np.stack([zeros, -half, np.full_like(half, FINGER_LENGTH)], axis=-1),
        ],
        axis=1,
    )
    strips = _strips(fingers, np.full(len(half), 4))
    # Every frame gets a row; a masked frame's row holds no strip, so the fingers vanish while masked.
    columns = rr.LineStrips3D.columns(strips=strips, colors=np.tile(BLOCK_COLORS[block], (len(half), 1))).partition(
        valid.astype(np.int64)
    )
    rec.send_columns(f"world/{block}/gripper", indexes=timeline.at(), columns=columns)


def _log_camera(rec: rr.RecordingStream, ep: Episode, cam: Camera, timeline: _Timeline, logged: Logged) -> None:
    path = camera_path(ep, cam)
    logged.camera_paths[cam.role] = path
    color = np.array([*BLOCK_COLORS["camera"], 255], dtype=np.uint8)
    frustum_colors = None
    if path.startswith("world/"):
        valid = ep.camera_pose_valid
        rows = np.flatnonzero(valid)
        pose = ep.camera_pose[rows, :7]
        rec.send_columns(
            path,
            indexes=timeline.at(rows),
            columns=rr.Transform3D.columns(translation=pose[:, :3], quaternion=pose[:, 3:7]),
        )
        if not valid.all():  # the pose holds its last valid value; a transparent frustum marks the gap
            frustum_colors = np.where(valid[:, None], color, 0).astype(np.uint8)
    if cam.intrinsics is not None:
        pinhole = rr.Pinhole(
            image_from_camera=cam.image_from_camera(),
            resolution=[cam.width, cam.height],
            camera_xyz=rr.ViewCoordinates.RDF,  # OpenCV optical frame (ARCHITECTURE.md §2)
            image_plane_distance=IMAGE_PLANE_DISTANCE,
            color=color if frustum_colors is None else None,  # a static value would win over the per-frame one
        )
        rec.log(path, pinhole, static=True)
        if frustum_colors is not None:
            rec.send_columns(path, indexes=timeline.at(), columns=rr.Pinhole.columns(color=frustum_colors))
    video_path = f"{path}/video"
    asset = _video_asset(cam.video_path)
    rec.log(video_path, asset, static=True)
    pts = np.sort(asset.read_frame_timestamps_nanos())  # presentation order, whatever the decode order
    frame_ns = 1_000_000_000 // ep.fps
    # A shared export file holds several episodes: this one starts at its first frame at/after from_timestamp.
    first = int(np.searchsorted(pts, round(cam.video_from_s * 1e9) - frame_ns // 2))
    frames = first + cam.video_frame
    if len(frames) and (frames.min() < 0 or frames.max() >= len(pts)):
        raise ViewError(
            f"{cam.video_path}: {cam.role} has {len(pts) - first} video frames from the episode's start, the frame "
            f"table refers to frame {int(cam.video_frame.max())}: video and frame table disagree "
            "(re-ingest or re-export)"
        )
    logged.video_pts_ns[cam.role] = pts[frames]
    rec.send_columns(video_path, indexes=timeline.at(), columns=rr.VideoFrameReference.columns_nanos(pts[frames]))


def _log_series(rec: rr.RecordingStream, ep: Episode, timeline: _Timeline, logged: Logged) -> None:
    for kind, values, mask, width in (
        ("state", ep.state, ep.state_mask, 2.0),
        ("action", ep.action, ep.action_mask, 1.0),
    ):
        for dim, name in enumerate(schemas.STATE_NAMES):
            rows = np.flatnonzero(mask[:, dim])
            if not len(rows):
                continue
            block, field_name = name.split(".", 1)
            logged.series_blocks.add(block)
            path = series_path(kind, name)
            rec.log(
                path,
                rr.SeriesLines(names=[f"{kind} {name}"], colors=[FIELD_COLORS[field_name]], widths=[width]),
                static=True,
            )
            rec.send_columns(path, indexes=timeline.at(rows), columns=rr.Scalars.columns(scalars=values[rows, dim]))
    rows = np.flatnonzero(ep.base_velocity_valid)
    if len(rows):
        logged.base_velocity = True
        for i, name in enumerate(schemas.BASE_VELOCITY_NAMES):
            path = f"plots/base_velocity/{name}"
            unit = "m/s" if name == "v" else "rad/s"
            rec.log(
                path,
                rr.SeriesLines(names=[f"base {name} [{unit}]"], colors=[FIELD_COLORS[name]], widths=[2.0]),
                static=True,
            )
            rec.send_columns(
                path, indexes=timeline.at(rows), columns=rr.Scalars.columns(scalars=ep.base_velocity[rows, i])
            )


def _log_text(rec: rr.RecordingStream, ep: Episode, timeline: _Timeline) -> None:
    if ep.task:
        rec.send_columns(
            "text/task", indexes=timeline.at([0]), columns=rr.TextLog.columns(text=[f"task: {ep.task}"], level=["INFO"])
        )
    spans = [s for s in ep.subtasks if 0 <= s.start < ep.frames]
    if spans:
        texts = [f"subtask {i + 1}/{len(spans)}: {s.text} (frames {s.start}–{s.end - 1})" for i, s in enumerate(spans)]
        rec.send_columns(
            "text/subtasks",
            indexes=timeline.at([s.start for s in spans]),
            columns=rr.TextLog.columns(text=texts, level=["INFO"] * len(spans)),
        )


def _episode_markdown(ep: Episode) -> str:
    lines = [
        f"## {ep.recording_id}",
        f"- from: {ep.origin}",
        f"- source: {ep.source} ({ep.embodiment}{', ' + ep.robot_type if ep.robot_type else ''})",
        f"- frames: {ep.frames} at {ep.fps} fps ({ep.frames / ep.fps:.2f} s)",
        f"- reference frame: {ep.reference_frame or 'unknown'}",
        f"- task: {ep.task or '(none)'}",
        "",
        "| block | frames with a valid state |",
        "|---|---|",
    ]
    for block, dims in POSE_BLOCKS.items():
        lines.append(f"| {block} | {int(ep.state_mask[:, dims].all(axis=1).sum())} |")
    for block, dim in GRIPPERS.items():
        lines.append(f"| {block} gripper | {int(ep.state_mask[:, dim].sum())} |")
    lines.append(f"| base (v, ω) | {int(ep.base_velocity_valid.sum())} |")
    lines += ["", "| camera | size | fx, fy, cx, cy |", "|---|---|---|"]
    for cam in ep.cameras:
        k = ", ".join(f"{v:.2f}" for v in cam.intrinsics) if cam.intrinsics else "unknown"
        lines.append(f"| {cam.role} | {cam.width}×{cam.height} | {k} |")
    if ep.subtasks:
        lines += ["", "| subtask | frames |", "|---|---|"] + [
            f"| {s.text} | {s.start}–{s.end - 1} |" for s in ep.subtasks
        ]
    return "\n".join(lines)


# -- one training window ----------------------------------------------------------------------------


def _offset_name(offset: int) -> str:
    return "t" if offset == 0 else f"t{offset}" if offset < 0 else f"t_plus_{offset}"


def _log_window(rec: rr.RecordingStream, ep: Episode, t: int, timeline: _Timeline, logged: Logged) -> None:
    """The sample at frame t exactly as `transforms.window` builds it for export statistics and the
    trainer: history camera poses, the anchor, the state and the action chunk, all in the anchor
    camera frame for human sources (robot windows stay in the robot frame). Static: one sample."""
    n = ep.frames
    if not 0 <= t < n:
        raise ViewError(f"--window {t}: the episode has frames 0..{n - 1}")
    spec = ep.window_spec
    index = window_index(n, spec, ep.camera_pose_valid, starts=[t])
    w = gather_windows(
        ep.state, ep.state_mask, ep.action, ep.action_mask, ep.camera_pose, ep.camera_pose_valid, spec,
        reanchor=ep.reanchored, starts=[t],
    )  # fmt: skip
    logged.window_frame = t
    rec.log("window", rr.ViewCoordinates.RDF if ep.reanchored else rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    _log_window_history(rec, ep, w, index, logged)
    if w.anchor_found[0]:
        position = int(np.flatnonzero(w.camera_history_valid[0])[0])  # the anchor rule: earliest usable
        pose = w.camera_history[0, position, :7]
        rec.log(
            "window/anchor",
            rr.Transform3D(translation=pose[:3], quaternion=pose[3:7]),
            rr.TransformAxes3D(2 * AXIS_LENGTH),
            static=True,
        )
    _log_window_poses(rec, w)
    chunk_frames = _log_window_chunk(rec, w, index, timeline)
    rec.log(
        "window/summary",
        rr.TextDocument(_window_markdown(ep, t, w, index, chunk_frames), media_type=rr.MediaType.MARKDOWN),
        static=True,
    )


def _log_window_history(rec: rr.RecordingStream, ep: Episode, w: Windows, index: WindowIndex, logged: Logged) -> None:
    """Each history frame the trainer gets a camera at: its pose, pinhole and video frame."""
    front = next((c for c in ep.cameras if c.role == "front"), None)
    front_video = f"{logged.camera_paths['front']}/video" if front is not None else None
    for i, offset in enumerate(ep.window_spec.history_offsets):
        if not w.camera_history_valid[0, i]:
            continue  # padding (before the episode) or no camera pose: the trainer gets no camera here
        frame = int(index.history[0, i])
        path = f"window/history/{_offset_name(offset)}"
        pose = w.camera_history[0, i, :7]
        rec.log(path, rr.Transform3D(translation=pose[:3], quaternion=pose[3:7]), static=True)
        if front is not None and front.intrinsics is not None:
            rec.log(
                path,
                rr.Pinhole(
                    image_from_camera=front.image_from_camera(),
                    resolution=[front.width, front.height],
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=IMAGE_PLANE_DISTANCE,
                ),
                static=True,
            )
        if front_video is not None:
            timestamp = rr.components.VideoTimestamp(nanoseconds=int(logged.video_pts_ns["front"][frame]))
            rec.log(
                f"{path}/video", rr.VideoFrameReference(timestamp=timestamp, video_reference=front_video), static=True
            )
        logged.window_history.append(path)


def _log_window_poses(rec: rr.RecordingStream, w: Windows) -> None:
    """Each block's state pose at t and its action chunk as points and a path (later steps paler)."""
    for block, dims in POSE_BLOCKS.items():
        if w.state_mask[0, dims].all():
            pose = w.state[0, dims]
            rec.log(
                f"window/state/{block}",
                rr.Transform3D(translation=pose[:3], quaternion=pose[3:7]),
                rr.TransformAxes3D(AXIS_LENGTH),
                static=True,
            )
        valid = w.action_mask[0][:, dims].all(axis=1)
        if valid.any():
            positions = w.action[0][:, dims][:, :3]
            fade = np.linspace(1.0, 0.35, len(positions))[valid, None]  # later steps of the chunk paler
            colors = (np.array(BLOCK_COLORS[block]) * fade).astype(np.uint8)
            path = f"window/action_chunk/{block}"
            rec.log(path, rr.Points3D(positions[valid], colors=colors, radii=[0.004]), static=True)
            _log_trajectory(rec, block, positions, valid, path)


def _log_window_chunk(
    rec: rr.RecordingStream, w: Windows, index: WindowIndex, timeline: _Timeline
) -> NDArray[np.int64]:
    """The chunk as series on the episode's own frames t … t+K−1, so it lines up with the raw action;
    returns the chunk's frames inside the episode."""
    inside = np.flatnonzero(index.chunk_valid[0])
    for dim, name in enumerate(schemas.STATE_NAMES):
        steps = inside[w.action_mask[0, inside, dim]]
        if not len(steps):
            continue
        path = "window/" + series_path("action", name)
        _, field_name = name.split(".", 1)
        rec.log(
            path,
            rr.SeriesLines(names=[f"window action {name}"], colors=[FIELD_COLORS[field_name]], widths=[2.0]),
            static=True,
        )
        rec.send_columns(
            path,
            indexes=timeline.at(index.chunk[0, steps]),
            columns=rr.Scalars.columns(scalars=w.action[0, steps, dim]),
        )
    return index.chunk[0, inside]


def _window_markdown(ep: Episode, t: int, w: Windows, index: WindowIndex, chunk_frames: NDArray[np.int64]) -> str:
    spec = ep.window_spec
    history = ", ".join(
        f"{_offset_name(o)} = frame {int(index.history[0, i])}"
        f"{'' if w.camera_history_valid[0, i] else ' (padding/invalid)'}"
        for i, o in enumerate(spec.history_offsets)
    )
    anchor = (
        f"frame {int(index.anchor[0])}"
        if w.anchor_found[0]
        else "none (no valid history camera pose: pose supervision dropped)"
    )
    pose_frame = (
        "the anchor camera (OpenCV optical), re-anchored"
        if ep.reanchored
        else "the robot frame (robots are not re-anchored)"
    )
    summary = [
        f"## training window at frame {t}",
        f"- history ({len(spec.history_offsets)} front-camera frames): {history}",
        f"- anchor: {anchor}",
        f"- frame of every pose here: {pose_frame}",
        f"- action chunk: frames {t}–{t + spec.chunk_length - 1} ({len(chunk_frames)} inside the episode, "
        f"{spec.chunk_length - len(chunk_frames)} padding)",
    ]
    return "\n".join(summary)


# -- layout -------------------------------------------------------------------------------------------


def build_blueprint(ep: Episode, logged: Logged) -> rrb.Blueprint:
    """3D view and camera views on the left, time series and text on the right."""
    spatial = [rrb.Spatial3DView(origin="world", name=f"3D: {ep.reference_frame or 'reference frame'}")]
    if logged.window_frame is not None:
        spatial.append(rrb.Spatial3DView(origin="window", name=f"training window t={logged.window_frame}"))
    cameras = rrb.Horizontal(
        *[rrb.Spatial2DView(origin=path, name=role) for role, path in logged.camera_paths.items()], name="cameras"
    )
    below = [cameras]
    if logged.window_history:
        below.append(
            rrb.Horizontal(
                *[rrb.Spatial2DView(origin=p, name=f"history {p.rsplit('/', 1)[1]}") for p in logged.window_history],
                name="window history",
            )
        )

    series = []
    for name, blocks in SERIES_GROUPS:
        if logged.series_blocks & set(blocks):
            contents = [f"plots/{kind}/{block}/**" for block in blocks for kind in ("state", "action")]
            series.append(rrb.TimeSeriesView(origin="plots", contents=contents, name=name))
    if logged.base_velocity:
        series.append(rrb.TimeSeriesView(origin="plots/base_velocity", name="base (v, ω)"))
    if logged.window_frame is not None:
        series.append(rrb.TimeSeriesView(origin="window/plots", name=f"window action chunk t={logged.window_frame}"))
    text = [
        rrb.TextLogView(origin="text", name="task and subtasks"),
        rrb.TextDocumentView(origin="episode", name="episode"),
    ]
    if logged.window_frame is not None:
        text.append(rrb.TextDocumentView(origin="window/summary", name="window"))

    window_tab = len(spatial) - 1  # open on the window when one was asked for
    left = rrb.Vertical(
        rrb.Tabs(*spatial, active_tab=window_tab), rrb.Tabs(*below, active_tab=len(below) - 1), row_shares=[3, 2]
    )
    if series:
        right = rrb.Vertical(
            rrb.Tabs(*series, active_tab=len(series) - 1 if logged.window_frame is not None else 0),
            rrb.Tabs(*text),
            row_shares=[3, 1],
        )
    else:  # nothing valid to plot (every state and action dim masked on every frame): the text alone
        right = rrb.Vertical(rrb.Tabs(*text))
    return rrb.Blueprint(
        rrb.Horizontal(left, right, column_shares=[3, 2]),
        rrb.TimePanel(timeline=FRAME_TIMELINE, fps=float(ep.fps), state="expanded"),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
    )
