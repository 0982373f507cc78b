"""Reading a recording with projectaria_tools: the VRS's RGB stream and calibration, and the MPS outputs
(closed-loop trajectory, online calibration, hand tracking). Nothing here is parsed by hand: every file
goes through projectaria_tools' own readers, and what they return becomes plain numpy arrays
(device-time int64 ns, xyz + xyzw poses) for `convert`."""

import logging
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import timedelta
from pathlib import Path

import numpy as np

from core.native import native_output_logged
from ingest.aria.errors import AriaDependencyError, MpsFileError, VrsReadError
from transforms import se3

try:
    from projectaria_tools.core import data_provider, mps
    from projectaria_tools.core.sensor_data import TimeDomain
except ImportError as exc:  # the episode fails with the install line, the others (other sources) go on
    raise AriaDependencyError(
        "projectaria-tools is not installed: pip install --no-deps 'projectaria-tools>=2.3,<3' "
        "(make setup does; see pyproject.toml for why --no-deps)"
    ) from exc

log = logging.getLogger(__name__)
HANDS = ("left", "right")


def _ns(stamp: timedelta) -> int:
    """A projectaria timestamp (a timedelta of device time, µs resolution) in int64 ns."""
    return (stamp // timedelta(microseconds=1)) * 1000


def _poses(matrices: list[np.ndarray], what: str) -> np.ndarray:
    """[N, 4, 4] → [N, 7] xyz + xyzw; a non-finite matrix is refused (NaN is never a pose)."""
    stacked = np.asarray(matrices, dtype=np.float64).reshape(-1, 4, 4)
    bad = ~np.isfinite(stacked).all(axis=(1, 2))
    if bad.any():
        raise MpsFileError(f"{what}: row {int(np.argmax(bad))} holds a NaN or infinite pose (or a zero quaternion)")
    return se3.matrix_to_pose(stacked) if len(stacked) else np.zeros((0, 7))


def _check_complete(path: Path, read: int, header: int = 1) -> None:
    """projectaria_tools' CSV/JSONL readers stop at the first value they cannot parse and return the rows
    before it, with only a log line: a file with more data lines than rows read is refused."""
    with open(path, "rb") as f:
        lines = sum(1 for line in f if line.strip())
    if read < lines - header:
        raise MpsFileError(
            f"{path}: projectaria_tools read {read} of its {lines - header} rows: row {read + 1} holds a value it "
            "cannot parse (NaN, text, a missing column); see its log line above"
        )


@dataclass(frozen=True)
class RgbStream:
    """The front camera as the VRS holds it, with its calibration at the stored image size."""

    provider: object  # projectaria_tools' VrsDataProvider (not picklable: used in this process only)
    stream_id: object
    width: int
    height: int
    nominal_fps: float
    stamps_ns: np.ndarray  # [N] int64, device time of each frame's capture
    device_camera: np.ndarray  # [7] T_device_camera, xyz + xyzw (factory calibration)
    focal: float  # Fisheye624's one focal length, pixels of the stored size
    cx: float
    cy: float
    model: str
    params: tuple[float, ...]  # the projection parameters after f, cx, cy (k0..k5, p0, p1, s0..s3)
    calibration: object  # the CameraCalibration at the stored size (unproject for the fov)
    start_epoch_s: int


def open_rgb(path: Path, label: str) -> RgbStream:
    """The RGB stream `label` of the VRS at `path`, its frame times and calibration."""
    with native_output_logged(log, f"{path}") as said:
        provider = data_provider.create_vrs_data_provider(str(path))
    if provider is None:
        said_so = said.summary() or "it says nothing more"
        raise VrsReadError(f"{path}: projectaria_tools cannot open it as a VRS file ({said_so})")
    stream_id = provider.get_stream_id_from_label(label) if label else None
    if stream_id is None or stream_id not in provider.get_all_streams():
        raise VrsReadError(f"{path}: no {label!r} stream (streams: {[str(s) for s in provider.get_all_streams()]})")
    count = provider.get_num_data(stream_id)
    if count < 1:
        raise VrsReadError(f"{path}: the {label!r} stream holds no frames")
    config = provider.get_image_configuration(stream_id)
    width, height = int(config.image_width), int(config.image_height)
    calibration = _calibration(provider, path, label, width, height)
    stamps = np.array(
        [provider.get_image_data_by_index(stream_id, i)[1].capture_timestamp_ns for i in range(count)], np.int64
    )
    params = np.asarray(calibration.get_projection_params(), dtype=np.float64)
    metadata = provider.get_metadata()
    return RgbStream(
        provider=provider,
        stream_id=stream_id,
        width=width,
        height=height,
        nominal_fps=float(config.nominal_rate_hz),
        stamps_ns=stamps,
        device_camera=_poses([calibration.get_transform_device_camera().to_matrix()], f"{path} calibration")[0],
        focal=float(calibration.get_focal_lengths()[0]),
        cx=float(calibration.get_principal_point()[0]),
        cy=float(calibration.get_principal_point()[1]),
        model=str(calibration.get_model_name()).rsplit(".", 1)[-1].lower(),
        params=tuple(float(p) for p in params[3:]),
        calibration=calibration,
        start_epoch_s=int(getattr(metadata, "start_time_epoch_sec", 0) or 0),
    )


def _calibration(provider, path: Path, label: str, width: int, height: int):
    """The factory CameraCalibration of `label`, rescaled to the stored image size (a binned stream)."""
    device = provider.get_device_calibration()
    camera = device.get_camera_calib(label) if device is not None else None
    if camera is None:
        raise VrsReadError(f"{path}: the VRS holds no device calibration of {label!r}")
    calib_w, calib_h = (int(v) for v in camera.get_image_size())
    if (calib_w, calib_h) == (width, height):
        return camera
    if calib_w * height != calib_h * width:
        raise VrsReadError(
            f"{path}: {label!r} frames are {width}x{height} but its calibration is for {calib_w}x{calib_h} "
            "(another aspect ratio: not a binned stream)"
        )
    return camera.rescale(np.array([width, height]), width / calib_w)


def frames(stream: RgbStream, path: Path) -> Iterator[np.ndarray]:
    """Each frame as the VRS decodes it (JPEG in Aria recordings): [H, W, 3] uint8 RGB."""
    for i in range(len(stream.stamps_ns)):
        image = np.asarray(stream.provider.get_image_data_by_index(stream.stream_id, i)[0].to_numpy_array())
        if image.ndim == 2:
            image = np.repeat(image[:, :, None], 3, axis=2)  # a grey stream: the front camera takes RGB
        if image.shape != (stream.height, stream.width, 3) or image.dtype != np.uint8:
            raise VrsReadError(
                f"{path}: frame {i} decodes to {image.shape} {image.dtype}, expected "
                f"({stream.height}, {stream.width}, 3) uint8 (a truncated or damaged record)"
            )
        yield image


def device_time_range(stream: RgbStream) -> tuple[int, int]:
    first = stream.provider.get_first_time_ns(stream.stream_id, TimeDomain.DEVICE_TIME)
    last = stream.provider.get_last_time_ns(stream.stream_id, TimeDomain.DEVICE_TIME)
    return int(first), int(last)


@dataclass(frozen=True)
class Trajectory:
    stamps_ns: np.ndarray  # [M] int64 device time
    poses: np.ndarray  # [M, 7] T_world_device, xyz + xyzw
    graph: str  # the graph_uid kept (the world frame); poses of other graphs are dropped


def read_trajectory(path: Path) -> Trajectory:
    """closed_loop_trajectory.csv through `mps.read_closed_loop_trajectory`, one world frame (graph)."""
    with native_output_logged(log, f"{path}"):
        rows = mps.read_closed_loop_trajectory(str(path))
    if not rows:
        raise MpsFileError(f"{path}: projectaria_tools reads no trajectory poses from it (wrong columns, or empty)")
    _check_complete(path, len(rows))
    graphs = [r.graph_uid for r in rows]
    graph = max(set(graphs), key=graphs.count)
    kept = [r for r in rows if r.graph_uid == graph]
    if len(kept) < len(rows):
        log.warning(
            "%s: %d poses of other graphs (world frames) than %s are not used", path, len(rows) - len(kept), graph
        )
    stamps = np.array([_ns(r.tracking_timestamp) for r in kept], dtype=np.int64)
    poses = _poses([r.transform_world_device.to_matrix() for r in kept], str(path))
    order = np.argsort(stamps, kind="stable")
    stamps, poses = stamps[order], poses[order]
    keep = np.concatenate([[True], np.diff(stamps) > 0])  # a repeated stamp: its first pose
    return Trajectory(stamps[keep], poses[keep], graph)


def read_online_extrinsics(path: Path, label: str) -> tuple[np.ndarray, np.ndarray]:
    """online_calibration.jsonl through `mps.read_online_calibration`: the device time of each record
    and its T_device_camera of `label` ([K], [K, 7]); records without that camera are left out."""
    with native_output_logged(log, f"{path}"):
        records = mps.read_online_calibration(str(path))
    _check_complete(path, len(records), header=0)
    stamps, matrices = [], []
    for record in records:
        camera = next((c for c in record.camera_calibs if c.get_label() == label), None)
        if camera is not None:
            stamps.append(_ns(record.tracking_timestamp))
            matrices.append(camera.get_transform_device_camera().to_matrix())
    if not stamps:
        raise MpsFileError(f"{path}: projectaria_tools reads no online calibration of {label!r} from it")
    return np.array(stamps, dtype=np.int64), _poses(matrices, str(path))


@dataclass(frozen=True)
class HandTrack:
    """One hand per MPS hand-tracking row: T_device_wrist (xyz + xyzw; identity rotation where the file
    has none), its confidence and whether the row tracks it."""

    stamps_ns: np.ndarray  # [K] int64 device time
    poses: dict[str, np.ndarray]  # side -> [K, 7]
    confidence: dict[str, np.ndarray]  # side -> [K] float (NaN: not tracked)
    has_rotation: bool  # hand_tracking_results.csv: True; wrist_and_palm_poses.csv: position only


def read_hands(path: Path) -> HandTrack:
    """hand_tracking_results.csv (`read_hand_tracking_results`) or wrist_and_palm_poses.csv
    (`read_wrist_and_palm_poses`), by the file's name."""
    full = "wrist_and_palm" not in path.name
    with warnings.catch_warnings(), native_output_logged(log, f"{path}"):  # the wrist-and-palm reader warns
        warnings.simplefilter("ignore")  # that it is to be deprecated
        reader = mps.hand_tracking.read_hand_tracking_results if full else mps.hand_tracking.read_wrist_and_palm_poses
        rows = reader(str(path))
    if not rows:
        raise MpsFileError(f"{path}: projectaria_tools reads no hand-tracking rows from it (wrong columns, or empty)")
    _check_complete(path, len(rows))
    stamps = np.array([_ns(r.tracking_timestamp) for r in rows], dtype=np.int64)
    poses, confidence = {}, {}
    for side in HANDS:
        pose = np.tile([0.0, 0, 0, 0, 0, 0, 1], (len(rows), 1))
        conf = np.full(len(rows), np.nan)
        for i, row in enumerate(rows):
            hand = getattr(row, f"{side}_hand")
            if hand is None:
                continue
            conf[i] = float(hand.confidence)
            if full:
                pose[i] = _pose_or_nan(hand.transform_device_wrist.to_matrix())
            else:
                pose[i, :3] = np.asarray(hand.wrist_position_device, dtype=np.float64)
        poses[side], confidence[side] = pose, conf
    order = np.argsort(stamps, kind="stable")
    return HandTrack(
        stamps[order], {s: p[order] for s, p in poses.items()}, {s: c[order] for s, c in confidence.items()}, full
    )


def _pose_or_nan(matrix: np.ndarray) -> np.ndarray:
    """A hand's pose, NaN where the file's values are not finite (that row is then not tracked)."""
    matrix = np.asarray(matrix, dtype=np.float64)
    return se3.matrix_to_pose(matrix) if np.isfinite(matrix).all() else np.full(7, np.nan)
