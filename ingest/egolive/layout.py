"""One EgoLive episode folder read through the `Layout` of `ingest.egolive.settings`, and the readers
that map its files onto the contract's conventions.

THE LAYOUT IS THE PROJECT'S ASSUMPTION, NOT EgoLive's PUBLISHED FORMAT (reference/ego_formats.md
§2.3): every file name, key and column comes from the shipped `settings.toml`, merged under a user's
`--settings FILE`. This module and the settings are the only places that know a file name, key or
column; the converter (`convert.py`) works on what the readers return:

- times: int64 nanoseconds on the source clock, strictly increasing (else `NonMonotonicTimestampError`);
- poses: `[x, y, z, qx, qy, qz, qw]` (xyzw, unit norm, checked on every row marked valid, else
  `NonUnitQuaternionError`); the camera trajectory as T_world_leftcam (OpenCV optical frame), the
  wrists in the frame `Layout.hands.frame` names; rows not marked valid may hold anything and are
  never read as values;
- intrinsics scaled to the stored video's size; subtask spans as source-fps frame indices with an
  exclusive end.
"""

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from core.paths import PathEscapeError, confined
from ingest.egolive.errors import (
    FileFormatError,
    FrameCountMismatchError,
    MissingFileError,
    MissingKeyError,
    NonMonotonicTimestampError,
    NonUnitQuaternionError,
    UnsafePathError,
)
from ingest.egolive.settings import FILE_ROLES, KEYPOINTS, Column, CsvLayout, Layout
from transforms import se3
from transforms.intrinsics import fov_from_focal
from transforms.sync import TimeSyncError, check_monotonic

if TYPE_CHECKING:
    import h5py


# -- what the readers return -----------------------------------------------------------------------


@dataclass
class PoseTrack:
    """A pose stream on its own clock. Rows not marked valid are zeros and are never interpolated."""

    label: str  # file (and key) it came from, for errors
    stamps_ns: np.ndarray  # [T] int64, strictly increasing
    poses: np.ndarray  # [T, 7] xyz + xyzw
    valid: np.ndarray  # [T] bool


@dataclass
class HandTrack(PoseTrack):
    frame: str = "world"  # frame of poses and keypoints: "world" or "left_camera"
    keypoints: np.ndarray | None = None  # [T, 21, 3]
    mano: dict[str, np.ndarray] | None = None  # raw column part -> [T, D] (only the keys present)


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int  # of the stored video the values are scaled to
    height: int
    model: str
    distortion: tuple[float, ...]

    @property
    def fov(self) -> tuple[float, float]:
        """(fov_y, fov_x) in radians from the pinhole focal lengths (ARCHITECTURE.md §2)."""
        return float(fov_from_focal(self.height, self.fy)), float(fov_from_focal(self.width, self.fx))


@dataclass(frozen=True)
class EpisodeInfo:
    task: str
    domain: str
    scene: str
    fps: int | None
    licence: str | None


@dataclass(frozen=True)
class Span:
    start: int  # source-fps left-video frame, inclusive
    end: int  # exclusive
    text: str


# -- readers ---------------------------------------------------------------------------------------


class EpisodeFolder:
    """One episode folder read through a `Layout`."""

    def __init__(self, folder: str | Path, layout: Layout) -> None:
        self.folder = Path(folder)
        self.layout = layout

    def file(self, role: str) -> Path | None:
        """The file for `role`; None when it is optional and absent, `MissingFileError` when required,
        `UnsafePathError` when it (a link) resolves outside the episode folder."""
        name = self.layout.file_name(role)
        try:
            path = confined(self.folder, name, f"{self.folder}: the layout's [files].{role}")
        except PathEscapeError as exc:
            raise UnsafePathError(str(exc)) from exc
        if path.is_file():
            return path
        if role in self.layout.optional_files:
            return None
        raise MissingFileError(f"{path}: missing (the layout's [files].{role} = {name!r})")

    def hashed_inputs(self) -> list[Path]:
        """Every file the conversion reads (the right video is only named in the catalog)."""
        roles = [r for r in FILE_ROLES if r != "right_video"]
        return [p for p in (self.file(r) for r in roles) if p is not None]

    # -- json ------------------------------------------------------------------------------------

    def _json(self, role: str) -> Any:
        path = self.file(role)
        try:
            return json.loads(path.read_bytes())
        except (ValueError, UnicodeDecodeError) as exc:
            raise FileFormatError(f"{path}: not valid JSON ({exc})") from exc

    def meta(self) -> EpisodeInfo:
        path, keys = self.file("meta"), self.layout.meta
        data = self._json("meta")
        if not isinstance(data, dict):
            raise FileFormatError(f"{path}: expected a JSON object")

        def text(key: str, required: bool = False) -> str:
            if key and key in data:
                return str(data[key])
            if required:
                raise MissingKeyError(f"{path}: no {key!r} (the layout's [meta].task)")
            return ""

        fps = data.get(keys.fps) if keys.fps else None
        if fps is not None and (
            isinstance(fps, bool) or not isinstance(fps, (int, float)) or fps <= 0 or fps != int(fps)
        ):
            raise FileFormatError(f"{path}: {keys.fps!r} = {fps!r} is not a positive whole frame rate")
        return EpisodeInfo(
            task=text(keys.task, required=True),
            domain=text(keys.domain),
            scene=text(keys.scene),
            fps=int(fps) if fps is not None else None,
            licence=text(keys.licence) or None,
        )

    def intrinsics(self, camera: str, video_size: tuple[int, int] | None) -> Intrinsics | None:
        """`camera` = "left" (required) or "right" (None when calib.json has no entry), with the values
        scaled from the calibrated image size to `video_size` (width, height) of the stored video."""
        path, c = self.file("calib"), self.layout.calib
        data = self._json("calib")
        key = c.left if camera == "left" else c.right
        entry = data.get(key) if isinstance(data, dict) else None
        if not isinstance(entry, dict):
            if camera == "right":
                return None
            raise MissingKeyError(f"{path}: no camera object {key!r} (the layout's [calib].{camera})")
        values = {}
        for name in ("fx", "fy", "cx", "cy", "width", "height", *(f"d:{k}" for k in c.distortion)):
            field_key = name[2:] if name.startswith("d:") else getattr(c, name)
            if field_key not in entry:
                raise MissingKeyError(f"{path}: camera {key!r} has no {field_key!r}")
            try:
                values[name] = float(entry[field_key])
            except (TypeError, ValueError) as exc:
                raise FileFormatError(
                    f"{path}: camera {key!r} {field_key!r} = {entry[field_key]!r} is not a number"
                ) from exc
        if not (values["fx"] > 0 and values["fy"] > 0 and values["width"] > 0 and values["height"] > 0):
            raise FileFormatError(f"{path}: camera {key!r} needs positive fx, fy, width, height")
        width, height = video_size or (int(values["width"]), int(values["height"]))
        sx, sy = width / values["width"], height / values["height"]
        return Intrinsics(
            fx=values["fx"] * sx,
            fy=values["fy"] * sy,
            cx=values["cx"] * sx,
            cy=values["cy"] * sy,
            width=int(width),
            height=int(height),
            model=c.model,
            distortion=tuple(values[f"d:{k}"] for k in c.distortion),
        )

    def subtasks(self) -> list[Span]:
        """Spans as written (source frames, exclusive end); [] when the optional file is absent."""
        path, s = self.file("subtasks"), self.layout.subtasks
        if path is None:
            return []
        data = self._json("subtasks")
        if s.list_key:
            if not isinstance(data, dict) or s.list_key not in data:
                raise MissingKeyError(f"{path}: no {s.list_key!r} (the layout's [subtasks].list_key)")
            data = data[s.list_key]
        if not isinstance(data, list):
            raise FileFormatError(f"{path}: expected a list of spans")
        spans = []
        for i, item in enumerate(data):
            if not isinstance(item, dict):
                raise FileFormatError(f"{path}: span {i} is not an object")
            for key in (s.start, s.end, s.text):
                if key not in item:
                    raise MissingKeyError(f"{path}: span {i} has no {key!r}")
            start, end = item[s.start], item[s.end]
            if not all(isinstance(v, int) and not isinstance(v, bool) for v in (start, end)):
                raise FileFormatError(f"{path}: span {i} has non-integer frames {start!r}, {end!r}")
            spans.append(Span(start, end + 1 if s.end_inclusive else end, str(item[s.text])))
        return spans

    # -- csv -------------------------------------------------------------------------------------

    def _csv(self, role: str, csv: CsvLayout, columns: list[Column]) -> list[np.ndarray]:
        """The named columns of a CSV file as string arrays (parsed by the caller)."""
        path = self.file(role)
        try:
            lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
        except UnicodeDecodeError as exc:
            raise FileFormatError(f"{path}: not a text file ({exc})") from exc
        if csv.header:
            if not lines:
                raise FileFormatError(f"{path}: empty file, expected a header line")
            header = [h.strip() for h in (lines[0].split(csv.delimiter) if csv.delimiter else lines[0].split())]
            missing = [c for c in columns if c not in header]
            if missing:
                raise MissingKeyError(
                    f"{path}: no column {', '.join(map(repr, missing))} in header {header} (the layout's [{role}])"
                )
            index = [header.index(c) for c in columns]
            lines = lines[1:]
        else:
            index = list(columns)
        if not lines:
            return [np.array([], dtype=str) for _ in columns]
        try:
            table = np.loadtxt(lines, dtype=str, delimiter=csv.delimiter, ndmin=2)
        except ValueError as exc:
            raise FileFormatError(f"{path}: rows do not all have the same columns ({exc})") from exc
        if max(index) >= table.shape[1]:
            raise FileFormatError(f"{path}: column {max(index)} asked for, rows have {table.shape[1]}")
        return [np.char.strip(table[:, i]) for i in index]

    @staticmethod
    def _stamps(values: np.ndarray, unit_ns: int, label: str) -> np.ndarray:
        try:
            if unit_ns == 1:
                stamps = values.astype(np.int64)
            else:
                stamps = np.rint(values.astype(np.float64) * unit_ns).astype(np.int64)
        except ValueError as exc:
            raise FileFormatError(f"{label}: timestamps are not numbers ({exc})") from exc
        return _monotonic(stamps, label)

    def frame_timestamps(self) -> np.ndarray:
        """Capture time (ns) of each left-video frame, in frame order."""
        ft = self.layout.frame_timestamps
        (column,) = self._csv("frame_timestamps", ft.csv, [ft.column])
        label = str(self.file("frame_timestamps"))
        if not len(column):
            raise FileFormatError(f"{label}: no frame timestamps")
        return self._stamps(column, ft.unit_ns, label)

    def camera_trajectory(self) -> PoseTrack:
        """T_world_leftcam rows, valid where present (and flagged tracked, if the layout names a column)."""
        cp = self.layout.camera_pose
        columns = [cp.timestamp, *cp.position, *cp.quaternion, *([cp.valid] if cp.valid is not None else [])]
        raw = self._csv("camera_pose", cp.csv, columns)
        label = str(self.file("camera_pose"))
        stamps = self._stamps(raw[0], cp.unit_ns, label) if len(raw[0]) else np.zeros(0, np.int64)
        try:
            values = np.stack(raw[1:8], axis=1).astype(np.float64) if len(stamps) else np.zeros((0, 7))
            valid = raw[8].astype(np.float64) != 0 if cp.valid is not None else np.ones(len(stamps), dtype=bool)
        except ValueError as exc:
            raise FileFormatError(f"{label}: pose values are not numbers ({exc})") from exc
        _check_poses(values, valid, label, "row")
        poses = np.zeros_like(values)
        if valid.any():
            poses[valid] = se3.matrix_to_pose(
                se3.compose(se3.pose_to_matrix(values[valid]), se3.pose_to_matrix(cp.trajectory_to_left_camera))
            )
        return PoseTrack(label, stamps, poses, valid)

    # -- hdf5 ------------------------------------------------------------------------------------

    def hand(self, side: str, frame_ns: np.ndarray) -> HandTrack:
        """One hand's wrist poses (xyzw), validity, keypoints and MANO parameters on the hands' clock."""
        import h5py  # here, not at the top: every command line imports this module, few read HDF5

        path, h = self.file("hands"), self.layout.hands
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise FileFormatError(f"{path}: not a readable HDF5 file ({exc})") from exc
        with f:
            pose_key = h.key(h.wrist_pose, side)
            pose = _h5(f, pose_key, path).astype(np.float64)
            t = len(pose)
            if pose.ndim != 2 or pose.shape[1] != 7:
                raise FileFormatError(
                    f"{path}: /{pose_key} has shape {list(pose.shape)}, expected [T, 7] (xyz + quaternion)"
                )
            if h.timestamps:
                stamps = _monotonic(_h5(f, h.timestamps, path).astype(np.int64).reshape(-1), f"{path}:/{h.timestamps}")
                if len(stamps) != t:
                    raise FileFormatError(f"{path}: /{h.timestamps} has {len(stamps)} rows, /{pose_key} has {t}")
            else:
                if t != len(frame_ns):
                    raise FrameCountMismatchError(
                        f"{path}: /{pose_key} has {t} rows but the left video has {len(frame_ns)} frames "
                        '(the layout\'s [hands].timestamps = "" means one row per video frame)'
                    )
                stamps = frame_ns
            valid_key = h.key(h.valid, side)
            valid = _h5(f, valid_key, path).reshape(-1)
            if len(valid) != t:
                raise FileFormatError(f"{path}: /{valid_key} has {len(valid)} rows, /{pose_key} has {t}")
            valid = valid.astype(bool)
            order = [h.quat_order.index(axis) for axis in "xyzw"]
            pose = np.concatenate([pose[:, :3], pose[:, 3:][:, order]], axis=1)
            _check_poses(pose, valid, f"{path}:/{pose_key}", "row")
            keypoints = None
            if h.keypoints_3d:
                kp_key = h.key(h.keypoints_3d, side)
                keypoints = _h5(f, kp_key, path).astype(np.float64)
                if keypoints.shape != (t, KEYPOINTS, 3):
                    raise FileFormatError(
                        f"{path}: /{kp_key} has shape {list(keypoints.shape)}, expected [{t}, {KEYPOINTS}, 3]"
                    )
                bad = valid & ~np.isfinite(keypoints).all(axis=(1, 2))
                if bad.any():
                    raise FileFormatError(f"{path}: /{kp_key} row {int(np.argmax(bad))} (marked valid) is not finite")
            mano = {}
            for part, template in h.mano:
                node = f.get(h.key(template, side))
                if isinstance(node, h5py.Dataset):  # optional: absent keys are simply not kept
                    values = np.asarray(node[()], dtype=np.float32)
                    if len(values) != t:
                        raise FileFormatError(
                            f"{path}: /{h.key(template, side)} has {len(values)} rows, /{pose_key} has {t}"
                        )
                    mano[part] = values.reshape(t, -1)
        poses = np.where(valid[:, None], pose, 0.0)
        return HandTrack(f"{path}:/{pose_key}", stamps, poses, valid, frame=h.frame, keypoints=keypoints, mano=mano)


def _h5(f: "h5py.File", key: str, path: Path) -> np.ndarray:
    import h5py

    node = f.get(key)
    if not isinstance(node, h5py.Dataset):
        raise MissingKeyError(f"{path}: no dataset /{key} (the layout's [hands])")
    return np.asarray(node[()])


def _monotonic(stamps: np.ndarray, label: str) -> np.ndarray:
    try:
        return check_monotonic(stamps, label)
    except TimeSyncError as exc:
        raise NonMonotonicTimestampError(str(exc)) from exc


def _check_poses(poses: np.ndarray, valid: np.ndarray, label: str, unit: str) -> None:
    """Every row marked valid: finite position, unit quaternion."""
    if not len(poses):
        return
    finite = np.isfinite(poses).all(axis=1)
    unit_norm = se3.check_unit_quaternions(poses[:, 3:])
    bad = valid & ~(finite & unit_norm)
    if bad.any():
        row = int(np.argmax(bad))
        norm = float(np.linalg.norm(poses[row, 3:]))
        kind = "non-finite" if not finite[row] else "zero" if norm < 1e-9 else f"non-unit (norm {norm:.4f})"
        raise NonUnitQuaternionError(
            f"{label}: {unit} {row} is marked valid but has a {kind} pose {np.round(poses[row], 4).tolist()}; "
            f"expected [x, y, z, qx, qy, qz, qw] with a unit quaternion ({int(bad.sum())} such rows)"
        )
