"""`ingest amp`: one bag → one workspace episode (frame table, three mp4 streams, catalog row).

Two passes over the bag. Pass 1 reads every small message (joints, CameraInfo, odometry) and the
image *stamps*, checks them, puts everything on the fps grid and computes poses. Pass 2 reads the
images again, decodes only the ones the grid uses and streams them into one encoder per camera, so an
episode's decoded video is never held in memory.
"""

import logging
from functools import partial
from pathlib import Path

import numpy as np
import pyarrow as pa
from rosbags.highlevel import AnyReader

import schemas
from core import __version__
from core.digest import sha256_digest
from core.video import JpegDecoder, StreamEncoder, VideoError, codec_by_name, cores_per_task
from core.workspace import Workspace
from ingest.amp import AmpJob
from ingest.amp import messages as m
from ingest.amp.bag import bag_files, open_bag
from ingest.amp.errors import (
    BagReadError,
    CameraInfoError,
    EpisodeTooShortError,
    JointValueError,
    MissingTopicError,
    TimestampError,
)
from ingest.amp.kinematics import piper
from ingest.amp.preflight import check_bag
from ingest.amp.settings import ARMS, Rig
from ingest.converter import Outcome
from ingest.errors import IngestError
from ingest.writer import CameraFile, CameraSync, EpisodeArrays, EpisodeMeta, lens_fields, write_episode
from schemas.arrow import fixed_list
from transforms import se3, sync

log = logging.getLogger(__name__)

SOURCE = "amp"
CONVERTER_VERSION = f"activescale-amp/{__version__}"
REQUIRED_SIGNALS = ("left_arm", "right_arm", "camera_arm")


class _Stream:
    """One topic's stamps and values, in arrays sized from the bag index (`msgcount`).

    Arrays rather than lists of messages keep pass 1's memory at a few bytes per sample, so peak
    memory does not grow with episode length.
    """

    def __init__(self, topic: str, msgtype: str, capacity: int, width: int = 0) -> None:
        self.topic = topic
        self.msgtype = msgtype
        self.count = 0
        self._stamps = np.empty(max(capacity, 1), dtype=np.int64)
        self._values = np.empty((max(capacity, 1), width), dtype=np.float64) if width else None
        self.info: list = []  # CameraInfo: only the first is kept

    @property
    def stamps(self) -> np.ndarray:
        return self._stamps[: self.count]

    @property
    def values(self) -> np.ndarray:
        return self._values[: self.count]

    def append(self, stamp_ns: int, value=None) -> None:
        if self.count == len(self._stamps):  # the index undercounted: grow instead of failing
            self._stamps = np.resize(self._stamps, 2 * self.count)
            if self._values is not None:
                self._values = np.resize(self._values, (2 * self.count, self._values.shape[1]))
        self._stamps[self.count] = stamp_ns
        if value is not None:
            self._values[self.count] = value
        self.count += 1


def hash_input(path: Path) -> str:
    """The bag's content hash: every file of it, by name and bytes."""
    return sha256_digest((file.name, partial(open, file, "rb")) for file in bag_files(path))


def convert(job: AmpJob) -> Outcome:
    """One bag → one episode (`ingest.converter.ingest_episode` runs it and locates its errors)."""
    path = Path(job.input_path)
    ws = Workspace(job.workspace)
    check_bag(path)  # before hashing: a zero-filled 40 GB file fails in milliseconds, not after reading it
    content_hash = hash_input(path)
    if job.unchanged(ws, content_hash):
        return Outcome("skipped")
    rig = job.rig
    with open_bag(path) as reader:
        conns = _resolve_connections(reader, rig)
        streams = _read_pass1(reader, conns, rig)
        intrinsics = _intrinsics(streams)
        grid, matches = _build_grid(streams, rig)
        arrays = _episode_arrays(streams, intrinsics, grid, matches, rig, job.describe())
        uses = _image_uses(streams, matches)
        cameras = [
            _camera_file(role, streams[role], intrinsics[role], uses[role], rig) for role in schemas.CAMERA_ROLES
        ]
        encode = partial(_encode_cameras, reader, conns, intrinsics, uses, len(grid), rig, job.codec)
        meta = EpisodeMeta(
            episode_id=job.episode_id,
            source=SOURCE,
            robot_type=rig.robot_type,
            fps=rig.fps,
            task=job.task if job.task is not None else rig.task,  # AMP bags carry no scene text or subtasks
            reference_frame="F_U",
            input_path=str(path),
            content_hash=content_hash,
            converter_version=CONVERTER_VERSION,
            licence=rig.licence,
            action_next_frame_dims=list(range(21)),  # realized poses at t+1; grippers are the teleop command
            start_time_ns=int(grid[0]),
        )
        episode = write_episode(ws, meta, arrays, cameras, FRAME_SCHEMA, write_media=encode)
    return Outcome("ingested", episode)


def _key(conn) -> tuple[int, int]:
    """A connection's identity across the files of one reader (ids restart in each split file)."""
    return id(conn.owner), conn.id


def _resolve_connections(reader: AnyReader, rig: Rig) -> dict[str, list]:
    """role → every connection of its topic: a split bag has one per file, a ROS 1 bag one per
    publisher; reading only the first would drop the others' messages without a word."""
    by_topic: dict[str, list] = {}
    for c in reader.connections:
        by_topic.setdefault(c.topic, []).append(c)
    wanted = {
        **dict.fromkeys(schemas.CAMERA_ROLES, m.IMAGE_TYPES),
        **{f"{role}_info": (m.CAMERA_INFO,) for role in schemas.CAMERA_ROLES},
        **dict.fromkeys(REQUIRED_SIGNALS, (m.JOINT_STATE,)),
        **{f"{arm}_command": (m.JOINT_STATE,) for arm in REQUIRED_SIGNALS},
        "base": m.BASE_TYPES,
    }
    conns: dict[str, list] = {}
    for role, types in wanted.items():
        topic = rig.topic(role)
        required = not (role.endswith("_command") or role == "base")
        found = [c for c in by_topic.get(topic, []) if c.msgcount] if topic else []
        if not found:
            if required:
                topics = ", ".join(sorted(by_topic)) or "none"
                kind = "no CameraInfo: topic" if role.endswith("_info") else "required topic"
                error = CameraInfoError if role.endswith("_info") else MissingTopicError
                raise error(
                    f"{kind} {topic} ({role}) is missing or empty (the bag's topics: {topics}; "
                    "map the rig's topics with --settings FILE, see `activescale settings amp`)"
                )
            continue
        kinds = sorted({c.msgtype for c in found})
        if len(kinds) > 1 or kinds[0] not in types:
            raise MissingTopicError(f"topic {topic} ({role}) has type {' and '.join(kinds)}, expected one of {types}")
        conns[role] = found
    return conns


def _read_pass1(reader: AnyReader, conns: dict, rig: Rig) -> dict[str, _Stream]:
    role_of = {_key(c): role for role, cs in conns.items() for c in cs}
    image_roles = set(schemas.CAMERA_ROLES)

    def width(role: str) -> int:
        if role in image_roles or role.endswith("_info"):
            return 0
        return 2 if role == "base" else 7

    streams = {
        role: _Stream(cs[0].topic, cs[0].msgtype, sum(int(c.msgcount) for c in cs), width(role))
        for role, cs in conns.items()
    }
    try:
        for conn, log_ns, raw in reader.messages(connections=[c for cs in conns.values() for c in cs]):
            role = role_of[_key(conn)]
            s = streams[role]
            if role in image_roles and rig.time_source == "log":
                s.append(int(log_ns))  # stamps only: images are decoded in pass 2
                continue
            if role.endswith("_info"):
                if not s.info:  # intrinsics come from the first CameraInfo
                    try:
                        s.info.append(m.camera_info(reader.deserialize(raw, conn.msgtype)))
                    except CameraInfoError as exc:
                        raise CameraInfoError(f"{conn.topic}: {exc}") from exc
                continue
            if role in image_roles:  # the stamp only: read from the header bytes, the image is decoded in pass 2
                stamp = m.raw_header_stamp_ns(raw, reader.is2)
                s.append(stamp if stamp > 0 else int(log_ns))
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = m.message_time_ns(msg, log_ns, rig.time_source)
            if role == "base":
                s.append(stamp, m.base_velocity(msg, conn.msgtype))
            else:
                try:
                    s.append(stamp, m.joint_positions(msg))
                except JointValueError as exc:
                    raise JointValueError(f"{s.topic}: message {s.count}: {exc.problem}") from exc
    except IngestError:
        raise
    except Exception as exc:  # truncated chunks, bad CDR, zstd/lz4 errors, ...
        raise BagReadError(f"bag is truncated or corrupt: {type(exc).__name__}: {exc}") from exc
    for role, s in streams.items():
        if role.endswith("_info"):
            continue
        try:
            sync.check_monotonic(s.stamps, f"{s.topic} ({role})")
        except sync.TimeSyncError as exc:
            raise TimestampError(str(exc)) from exc
    return streams


def _intrinsics(streams: dict[str, _Stream]) -> dict[str, m.Intrinsics]:
    return {role: streams[f"{role}_info"].info[0] for role in schemas.CAMERA_ROLES}


def _build_grid(streams: dict[str, _Stream], rig: Rig):
    required = [*schemas.CAMERA_ROLES, *REQUIRED_SIGNALS]
    start = max(streams[r].stamps[0] for r in required)
    end = min(streams[r].stamps[-1] for r in required)
    duration = (end - start) / sync.NS_PER_S
    if duration < rig.min_duration_s:
        raise EpisodeTooShortError(
            f"only {max(duration, 0.0):.2f} s of data common to all required streams (minimum {rig.min_duration_s:g} s)"
        )
    grid = sync.make_grid(start, end, rig.fps)
    matches = {
        role: sync.nearest_frames(streams[role].stamps, grid, rig.image_tolerance_ns) for role in schemas.CAMERA_ROLES
    }
    return grid, matches


def _checked_joints(stream: _Stream, arm: str, rig: Rig) -> np.ndarray:
    """Feedback positions [M, 7] after the unit fix, with NaN and limit checks on the raw samples."""
    values = np.asarray(stream.values, dtype=np.float64)
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise JointValueError(f"{stream.topic}: NaN/inf in position[{col}] of message {row}")
    kin = piper(rig.arms[arm].kinematics)
    q = values[:, :6] * rig.joint_position_scale
    tol = rig.joint_limit_tolerance
    outside = (q < kin.lower - tol) | (q > kin.upper + tol)
    if outside.any():
        row, col = np.argwhere(outside)[0]
        raise JointValueError(
            f"{stream.topic}: joint{col + 1} = {q[row, col]:.4f} rad in message {row} is outside its limits "
            f"[{kin.lower[col]:.4f}, {kin.upper[col]:.4f}] ({kin.variant})"
        )
    return values


def _pose_of(mat: np.ndarray) -> np.ndarray:
    return se3.continuous_poses(se3.matrix_to_pose(mat))


# What a silent stream masks: the state/action dimensions its values fill (ARCHITECTURE.md §2.1).
ARM_DIMS = {
    "left": [*range(schemas.LEFT_EE_SLICE.start, schemas.LEFT_EE_SLICE.stop), schemas.LEFT_GRIPPER],
    "right": [*range(schemas.RIGHT_EE_SLICE.start, schemas.RIGHT_EE_SLICE.stop), schemas.RIGHT_GRIPPER],
    "camera": list(range(schemas.CAMERA_SLICE.start, schemas.CAMERA_SLICE.stop)),
}
MASKED_BY = {
    **{f"{arm}_arm": f"{arm} arm state and action" for arm in ("left", "right")},
    "camera_arm": "camera pose, camera arm state and action",
    **{f"{arm}_arm_command": f"{arm} arm commands" for arm in ARMS},
    "base": "base velocity",
    **dict.fromkeys(schemas.CAMERA_ROLES, "dropped frames"),
}


def _valid_ticks(streams: dict, grid: np.ndarray, rig: Rig, where: str) -> dict[str, np.ndarray]:
    """role → ticks with samples on both sides at most `sync.max_gap_s` apart (`sync.bridged`), for
    every joint, command and odometry stream. Streams with a longer gap inside the episode (a stalled
    topic, split files far apart in time) get one warning per episode, cameras included (their ticks
    there are dropped frames already: the last image repeats, one mp4 frame per row)."""
    valid, silent = {}, []
    for role, stream in streams.items():
        if role.endswith("_info"):
            continue
        if role not in schemas.CAMERA_ROLES:
            valid[role] = sync.bridged(stream.stamps, grid, rig.max_gap_ns)
        spans = sync.gaps(stream.stamps, rig.max_gap_ns, int(grid[0]), int(grid[-1]))
        if len(spans):
            longest = spans[np.argmax(spans[:, 1] - spans[:, 0])]
            seconds = [(x - grid[0]) / sync.NS_PER_S for x in longest]
            silent.append((role, *seconds, f"{stream.topic} ({MASKED_BY[role]}) {seconds[0]:.2f}-{seconds[1]:.2f} s"))
    required = {*schemas.CAMERA_ROLES, *REQUIRED_SIGNALS}
    if required <= {role for role, *_ in silent}:  # nothing recorded: split files far apart, a paused recorder
        start = min(first for role, first, _, _ in silent if role in required)
        end = max(last for role, _, last, _ in silent if role in required)
        log.warning(
            "%s: the recording has a gap: every stream is silent from %.2f to %.2f s into the episode (longer than "
            "sync.max_gap_s = %g s); state, action and camera pose are masked there, not interpolated, and the "
            "cameras' ticks there are dropped frames",
            where,
            start,
            end,
            rig.max_gap_ns / sync.NS_PER_S,
        )
    elif silent:
        log.warning(
            "%s: streams silent for longer than sync.max_gap_s = %g s, masked there, not interpolated (the "
            "longest gap of each, in s from the episode start): %s",
            where,
            rig.max_gap_ns / sync.NS_PER_S,
            "; ".join(text for *_, text in silent),
        )
    return valid


def _arm_poses(streams, grid, rig: Rig, raw: dict) -> tuple[dict, dict]:
    """Per arm, F_U poses [N, 7] and gripper openings [N] from the feedback on the grid; the feedback
    and the commands (with their validity) go into `raw`."""
    n = len(grid)
    u_from_cambase = se3.invert(se3.translation([0.0, 0.0, -rig.frame_u_below]))
    poses, grippers = {}, {}
    for arm in ARMS:
        stream = streams[f"{arm}_arm"]
        values = _checked_joints(stream, arm, rig)
        on_grid = sync.interpolate(stream.stamps, values, grid)
        raw[f"{arm}_feedback"] = on_grid
        arm_rig = rig.arms[arm]
        flange = piper(arm_rig.kinematics).flange_poses(on_grid[:, :6] * rig.joint_position_scale)
        tip = arm_rig.camera_pose if arm == "camera" else arm_rig.tool_pose
        chain = se3.compose(u_from_cambase, se3.pose_to_matrix(arm_rig.base_pose), flange, se3.pose_to_matrix(tip))
        poses[arm] = _pose_of(chain)
        grippers[arm] = np.clip(on_grid[:, 6] / arm_rig.gripper_full_opening, 0.0, 1.0)
        cmd = streams.get(f"{arm}_arm_command")
        if cmd is not None:
            cmd_values = np.asarray(cmd.values, dtype=np.float64)
            if not np.all(np.isfinite(cmd_values)):
                raise JointValueError(f"{cmd.topic}: NaN/inf in a command")
            cmd_grid = sync.interpolate(cmd.stamps, cmd_values, grid)
        else:
            cmd_grid = np.zeros((n, 7))
        raw[f"{arm}_command"] = cmd_grid
    return poses, grippers


def _state_action(poses: dict, grippers: dict, raw: dict, valid: dict, rig: Rig) -> tuple[np.ndarray, ...]:
    """The 23-D state (feedback poses and grippers) and action (the realized poses at t+1 and the
    commanded grippers), with their masks from the streams' valid ticks."""
    n = len(poses["left"])
    pose_stack = np.concatenate([poses["left"], poses["right"], poses["camera"]], axis=1)  # [N, 21]
    state = np.concatenate([pose_stack, grippers["left"][:, None], grippers["right"][:, None]], axis=1)
    next_poses = np.concatenate([pose_stack[1:], pose_stack[-1:]], axis=0)  # realized pose at t+1
    cmd_grip = {
        arm: np.clip(raw[f"{arm}_command"][:, 6] / rig.arms[arm].gripper_full_opening, 0.0, 1.0)
        for arm in ("left", "right")
    }
    action = np.concatenate([next_poses, cmd_grip["left"][:, None], cmd_grip["right"][:, None]], axis=1)
    state_mask = np.ones((n, schemas.STATE_DIM), dtype=bool)
    action_mask = np.ones((n, schemas.STATE_DIM), dtype=bool)
    for arm, dims in ARM_DIMS.items():
        arm_valid = valid[f"{arm}_arm"]
        state_mask[:, dims] = arm_valid[:, None]
        # action_t holds the realized pose at t+1 (the last tick repeats)
        action_mask[:, dims[:7]] = np.concatenate([arm_valid[1:], arm_valid[-1:]])[:, None]
    action_mask[:, schemas.LEFT_GRIPPER] = raw["left_command_valid"]
    action_mask[:, schemas.RIGHT_GRIPPER] = raw["right_command_valid"]
    return state, state_mask, action, action_mask


def _raw_columns(raw: dict) -> dict[str, pa.Array]:
    """The joints as recorded (feedback and commands on the grid), beside the contract's columns."""
    columns = {}
    for arm in ARMS:
        columns[f"amp.{arm}_arm.joint_feedback"] = fixed_list(raw[f"{arm}_feedback"])
        columns[f"amp.{arm}_arm.joint_feedback_valid"] = pa.array(raw[f"{arm}_feedback_valid"])
        columns[f"amp.{arm}_arm.joint_command"] = fixed_list(raw[f"{arm}_command"])
        columns[f"amp.{arm}_arm.joint_command_valid"] = pa.array(raw[f"{arm}_command_valid"])
    return columns


def _episode_arrays(streams, intrinsics, grid, matches, rig: Rig, where: str = "") -> EpisodeArrays:
    """The episode on the fps grid: poses by forward kinematics, masked where a stream is silent."""
    n = len(grid)
    valid = _valid_ticks(streams, grid, rig, where)
    raw = {}
    poses, grippers = _arm_poses(streams, grid, rig, raw)
    for arm in ARMS:
        command = f"{arm}_arm_command"
        raw[f"{arm}_feedback_valid"] = valid[f"{arm}_arm"]
        raw[f"{arm}_command_valid"] = valid[command] if command in valid else np.zeros(n, dtype=bool)
    state, state_mask, action, action_mask = _state_action(poses, grippers, raw, valid, rig)
    front = intrinsics["front"]
    camera_pose = np.concatenate([poses["camera"], np.tile([front.fov_y, front.fov_x], (n, 1))], axis=1)
    base = streams.get("base")
    if base is not None:
        base_velocity, base_valid = sync.interpolate(base.stamps, np.asarray(base.values), grid), valid["base"]
    else:
        base_velocity, base_valid = np.zeros((n, 2)), np.zeros(n, dtype=bool)
    return EpisodeArrays(
        state,
        state_mask,
        action,
        action_mask,
        camera_pose,
        valid["camera_arm"],
        base_velocity,
        base_valid,
        extra=_raw_columns(raw),
        timestamp_ns=grid - grid[0],
        camera_sync={r: CameraSync(matches[r].error_ns, matches[r].dropped) for r in schemas.CAMERA_ROLES},
    )


RAW_COLUMNS = [
    f
    for arm in ARMS
    for f in (
        pa.field(f"amp.{arm}_arm.joint_feedback", pa.list_(pa.float32(), 7)),  # as recorded: 6 rad + gripper m
        pa.field(f"amp.{arm}_arm.joint_feedback_valid", pa.bool_()),  # false across a gap over sync.max_gap_s
        pa.field(f"amp.{arm}_arm.joint_command", pa.list_(pa.float32(), 7)),
        pa.field(f"amp.{arm}_arm.joint_command_valid", pa.bool_()),
    )
]
FRAME_SCHEMA = schemas.frame_schema_with(RAW_COLUMNS)


def _decoded_image(msg, conn, cam: m.Intrinsics, jpeg: JpegDecoder | None) -> tuple:
    """The image for the encoder: a yuv420p frame straight from a 4:2:0 JPEG (`JpegDecoder`), else
    an RGB/BGR array."""
    frame = jpeg.decode(msg.data) if jpeg is not None and m.is_jpeg(msg, conn.msgtype) else None
    image, pix_fmt = (frame, "frame") if frame is not None else m.decode_image(msg, conn.msgtype)
    size = (frame.height, frame.width) if frame is not None else image.shape[:2]
    if size != (cam.height, cam.width):
        raise CameraInfoError(
            f"{conn.topic}: image is {size[1]}x{size[0]} but CameraInfo says {cam.width}x{cam.height}"
        )
    return image, pix_fmt


def _image_uses(streams: dict[str, _Stream], matches: dict) -> dict[str, np.ndarray]:
    """Per camera, how many grid ticks use each of its images (0: outside the grid, or a neighbour
    was nearer; more than 1: a dropped frame repeats it)."""
    return {
        role: np.bincount(matches[role].index, minlength=len(streams[role].stamps)) for role in schemas.CAMERA_ROLES
    }


def _camera_file(role: str, stream: _Stream, cam: m.Intrinsics, uses: np.ndarray, rig: Rig) -> CameraFile:
    """What the catalog says of a camera whose mp4 `_encode_cameras` writes."""
    return CameraFile(
        role=role,
        label=stream.topic,
        **lens_fields(cam),
        source_frame_count=int(np.count_nonzero(uses)),
        source_missing_frames=sync.count_missing_frames(stream.stamps, rig.fps),
    )


def _open_encoders(media_tmp: Path, intrinsics: dict, rig: Rig, codec) -> dict[str, StreamEncoder]:
    """One encoder per camera; the three encode side by side, sharing the task's cores."""
    threads = max(1, cores_per_task() // len(schemas.CAMERA_ROLES))
    encoders: dict[str, StreamEncoder] = {}
    try:
        for role in schemas.CAMERA_ROLES:
            cam = intrinsics[role]
            encoders[role] = StreamEncoder(
                media_tmp / f"{role}.mp4", cam.width, cam.height, rig.fps, codec, queue_size=32, threads=threads
            )
    except BaseException:
        for enc in encoders.values():
            enc.abort()
        raise
    return encoders


def _encode_cameras(
    reader, conns, intrinsics, uses: dict[str, np.ndarray], n: int, rig: Rig, codec_name: str, media_tmp: Path
) -> None:
    """Pass 2: every camera's images the grid uses, decoded and encoded into `media_tmp/<role>.mp4`
    (`write_episode` checks the files)."""
    codec = codec_by_name(codec_name)
    seen = dict.fromkeys(schemas.CAMERA_ROLES, 0)
    role_of = {_key(c): r for r in schemas.CAMERA_ROLES for c in conns[r]}
    # One JPEG decoder per camera: each is used only on its camera's encoder thread.
    jpegs = {role: JpegDecoder() if codec.pix_fmt == "yuv420p" else None for role in schemas.CAMERA_ROLES}
    encoders = _open_encoders(media_tmp, intrinsics, rig, codec)
    try:
        try:
            for conn, _, raw in reader.messages(connections=[c for r in schemas.CAMERA_ROLES for c in conns[r]]):
                role = role_of[_key(conn)]
                k = seen[role]
                seen[role] += 1
                count = int(uses[role][k])
                if count == 0:
                    continue  # outside the grid, or a neighbour was nearer
                msg = reader.deserialize(raw, conn.msgtype)
                # Decoded on the camera's encoder thread: the three cameras decode in parallel and
                # the queues hold compressed messages, not images.
                encoders[role].write_deferred(partial(_decoded_image, msg, conn, intrinsics[role], jpegs[role]), count)
            written = {role: enc.close() for role, enc in encoders.items()}
            encoders.clear()
        except (IngestError, VideoError):
            raise
        except Exception as exc:
            raise BagReadError(f"bag is truncated or corrupt: {type(exc).__name__}: {exc}") from exc
    finally:
        for enc in encoders.values():
            enc.abort()
    for role in schemas.CAMERA_ROLES:
        if written[role] != n:
            raise BagReadError(f"{role}: wrote {written[role]} video frames for {n} grid ticks")
