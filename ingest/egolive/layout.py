"""The EgoLive file layout, and the readers that map those files onto the contract's conventions.

THIS LAYOUT IS THE PROJECT'S ASSUMPTION, NOT EgoLive's PUBLISHED FORMAT: EgoLive has not published
its containers, folder layout, key names, dtypes or pose conventions (reference/ego_formats.md §2.3).
Every name comes from the shipped `layout.toml` (invented after §2.2 and the placeholder of §4.2),
merged under a user's `--layout FILE`, so adapting to the real release means editing one data file.
This module and `layout.toml` are the only places that know a file name, key or column; the
converter (`convert.py`) works on what the readers return:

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
from core.settings import Range, load_settings, unit_quaternion_pose
from ingest.egolive.errors import (
    FileFormatError,
    FrameCountMismatchError,
    LayoutFileError,
    MissingFileError,
    MissingKeyError,
    NonMonotonicTimestampError,
    NonUnitQuaternionError,
    UnsafePathError,
)
from transforms import se3
from transforms.sync import TimeSyncError, check_monotonic

if TYPE_CHECKING:
    import h5py

FILE_ROLES = ("left_video", "right_video", "calib", "camera_pose", "hands", "subtasks", "meta", "frame_timestamps")
OPTIONAL_ROLES = ("right_video", "subtasks")  # the only files an episode can be converted without
UNIT_NS = {"ns": 1, "us": 10**3, "ms": 10**6, "s": 10**9}
HAND_SIDES = ("left", "right")
MANO_PARTS = ("mano_global_orient", "mano_hand_pose", "mano_betas")
HAND_FRAMES = ("world", "left_camera")
KEYPOINTS = 21

Column = str | int  # a header name, or a 0-based column number for header-less files


# -- the layout ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CsvLayout:
    delimiter: str | None  # None = any whitespace
    header: bool


@dataclass(frozen=True)
class FrameTimestampsLayout:
    csv: CsvLayout
    column: Column
    unit_ns: int


@dataclass(frozen=True)
class CameraPoseLayout:
    csv: CsvLayout
    timestamp: Column
    unit_ns: int
    position: tuple[Column, ...]
    quaternion: tuple[Column, ...]  # x, y, z, w
    valid: Column | None
    trajectory_to_left_camera: tuple[float, ...]


@dataclass(frozen=True)
class CalibLayout:
    left: str
    right: str
    model: str
    fx: str
    fy: str
    cx: str
    cy: str
    distortion: tuple[str, ...]
    width: str
    height: str


@dataclass(frozen=True)
class HandsLayout:
    timestamps: str  # "" = row k is left-video frame k
    frame: str  # "world" | "left_camera"
    quat_order: str  # "xyzw" | "wxyz"
    wrist_pose: str
    valid: str
    keypoints_3d: str  # "" = not shipped
    mano: tuple[tuple[str, str], ...]  # (raw column part, key template); "" templates dropped
    sides: tuple[tuple[str, str], ...]  # (contract side, value for {side})

    def key(self, template: str, side: str) -> str:
        return template.replace("{side}", dict(self.sides)[side])


@dataclass(frozen=True)
class SubtasksLayout:
    list_key: str
    start: str
    end: str
    text: str
    end_inclusive: bool


@dataclass(frozen=True)
class MetaLayout:
    task: str
    domain: str
    scene: str
    fps: str
    licence: str


@dataclass(frozen=True)
class Layout:
    robot_type: str
    reference_frame: str
    licence: str
    folder_glob: str
    files: tuple[tuple[str, str], ...]  # (role, file name)
    optional_files: frozenset[str]
    source_fps: int
    target_fps: int
    max_gap_source_frames: float
    frame_timestamps: FrameTimestampsLayout
    camera_pose: CameraPoseLayout
    calib: CalibLayout
    hands: HandsLayout
    subtasks: SubtasksLayout
    meta: MetaLayout
    canonical: str  # the merged layout as sorted JSON: part of each episode's content hash
    source_file: str

    def file_name(self, role: str) -> str:
        return dict(self.files)[role]


SHIPPED_LAYOUT = Path(__file__).with_name("layout.toml")
# The range of every numeric key (`core.settings.check_ranges`; first matching pattern); layout.toml
# states the same. CSV columns given as numbers (header = false) are 0-based column numbers.
RANGES = {
    "timing.source_fps": Range(1, 1000, "Hz"),
    "timing.target_fps": Range(1, 1000, "Hz"),
    "timing.max_gap_source_frames": Range(1.0, 1000.0, "source frames"),
    "camera_pose.trajectory_to_left_camera": Range(-10.0, 10.0, "m"),
    "camera_pose.*": Range(0, 10000, "(column number)"),
    "frame_timestamps.*": Range(0, 10000, "(column number)"),
}


def default_layout_text() -> str:
    return SHIPPED_LAYOUT.read_text()


def _unit(value: Any, where: str) -> int:
    if value not in UNIT_NS:
        raise LayoutFileError(f"{where} must be one of {sorted(UNIT_NS)}, got {value!r}")
    return UNIT_NS[value]


def _csv(section: dict, where: str) -> CsvLayout:
    delimiter = section["delimiter"]
    if not isinstance(delimiter, str) or not delimiter:
        raise LayoutFileError(f'{where}.delimiter must be a character or "whitespace", got {delimiter!r}')
    return CsvLayout(None if delimiter == "whitespace" else delimiter, bool(section["header"]))


def _column(value: Any, csv: CsvLayout, where: str) -> Column:
    wanted = str if csv.header else int
    if not isinstance(value, wanted) or isinstance(value, bool) or value == "":
        kind = "a header name" if csv.header else "a 0-based column number (header = false)"
        raise LayoutFileError(f"{where} must be {kind}, got {value!r}")
    return value


def _columns(values: Any, count: int, csv: CsvLayout, where: str) -> tuple[Column, ...]:
    if not isinstance(values, list) or len(values) != count:
        raise LayoutFileError(f"{where} must list {count} columns, got {values!r}")
    return tuple(_column(v, csv, where) for v in values)


def _pose(value: Any, where: str) -> tuple[float, ...]:
    return unit_quaternion_pose(value, where, LayoutFileError)


def load_layout(path: str | Path | None = None) -> Layout:
    """The shipped layout.toml, with the user's file (if any) merged over it."""
    # CSV column specs are a header name or a column number (header = false): `_column` checks them
    data, source = load_settings(
        SHIPPED_LAYOUT,
        path,
        open_tables=("camera_pose", "frame_timestamps"),
        ranges=RANGES,
        error=LayoutFileError,
        what="layout file",
    )
    source = "default layout" if path is None else source
    try:
        return _parse(data, source)
    except KeyError as exc:
        raise LayoutFileError(f"{source}: missing key {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise LayoutFileError(f"{source}: bad value ({exc})") from exc


def _parse(data: dict, source: str) -> Layout:
    files = data["files"]
    names = tuple((role, str(files[role])) for role in FILE_ROLES)
    for role, name in names:  # the same rule as folder_glob: a name inside the episode folder
        parts = Path(name.replace("\\", "/")).parts
        if not name or "\x00" in name or Path(name).is_absolute() or name.startswith("\\") or ".." in parts:
            raise LayoutFileError(
                f"{source}: [files].{role} {name!r} must be a file name inside the episode folder (relative, no '..')"
            )
    optional = frozenset(str(r) for r in files.get("optional", []))
    if optional - set(OPTIONAL_ROLES):
        raise LayoutFileError(
            f"{source}: [files].optional may list only {list(OPTIONAL_ROLES)}, got {sorted(optional)}"
        )
    timing = data["timing"]
    source_fps, target_fps = int(timing["source_fps"]), int(timing["target_fps"])
    if source_fps <= 0 or target_fps <= 0:
        raise LayoutFileError(f"{source}: [timing] fps must be positive")
    max_gap = float(timing["max_gap_source_frames"])
    if not max_gap >= 1.0:
        raise LayoutFileError(
            f"{source}: [timing].max_gap_source_frames must be >= 1 (one source period), got {max_gap}"
        )

    ft = data["frame_timestamps"]
    ft_csv = _csv(ft, f"{source}: [frame_timestamps]")
    frame_timestamps = FrameTimestampsLayout(
        ft_csv,
        _column(ft["column"], ft_csv, f"{source}: [frame_timestamps].column"),
        _unit(ft["unit"], f"{source}: [frame_timestamps].unit"),
    )

    cp = data["camera_pose"]
    cp_csv = _csv(cp, f"{source}: [camera_pose]")
    valid = cp.get("valid", "")
    camera_pose = CameraPoseLayout(
        csv=cp_csv,
        timestamp=_column(cp["timestamp"], cp_csv, f"{source}: [camera_pose].timestamp"),
        unit_ns=_unit(cp["unit"], f"{source}: [camera_pose].unit"),
        position=_columns(cp["position"], 3, cp_csv, f"{source}: [camera_pose].position"),
        quaternion=_columns(cp["quaternion"], 4, cp_csv, f"{source}: [camera_pose].quaternion"),
        valid=None if valid == "" else _column(valid, cp_csv, f"{source}: [camera_pose].valid"),
        trajectory_to_left_camera=_pose(
            cp["trajectory_to_left_camera"], f"{source}: [camera_pose].trajectory_to_left_camera"
        ),
    )

    c = data["calib"]
    calib = CalibLayout(
        left=str(c["left"]), right=str(c["right"]), model=str(c["model"]),
        fx=str(c["fx"]), fy=str(c["fy"]), cx=str(c["cx"]), cy=str(c["cy"]),
        distortion=tuple(str(k) for k in c["distortion"]), width=str(c["width"]), height=str(c["height"]),
    )  # fmt: skip

    h = data["hands"]
    if h["frame"] not in HAND_FRAMES:
        raise LayoutFileError(f"{source}: [hands].frame must be one of {HAND_FRAMES}, got {h['frame']!r}")
    if sorted(str(h["quat_order"])) != sorted("xyzw") or len(h["quat_order"]) != 4:
        raise LayoutFileError(
            f"{source}: [hands].quat_order must be a permutation of 'xyzw' (e.g. 'wxyz'), got {h['quat_order']!r}"
        )
    sides = h["sides"]
    hands = HandsLayout(
        timestamps=str(h["timestamps"]),
        frame=str(h["frame"]),
        quat_order=str(h["quat_order"]),
        wrist_pose=str(h["wrist_pose"]),
        valid=str(h["valid"]),
        keypoints_3d=str(h.get("keypoints_3d", "")),
        mano=tuple((part, str(h[part])) for part in MANO_PARTS if h.get(part)),
        sides=tuple((side, str(sides[side])) for side in HAND_SIDES),
    )
    if not hands.wrist_pose or not hands.valid:
        raise LayoutFileError(f"{source}: [hands].wrist_pose and [hands].valid must name keys")

    s = data["subtasks"]
    subtasks = SubtasksLayout(
        str(s["list_key"]), str(s["start"]), str(s["end"]), str(s["text"]), bool(s["end_inclusive"])
    )
    m = data["meta"]
    meta = MetaLayout(*(str(m[k]) for k in ("task", "domain", "scene", "fps", "licence")))
    folder_glob = str(data["episode"]["folder_glob"])
    if not folder_glob or folder_glob.startswith(("/", "\\")) or ".." in Path(folder_glob).parts:
        raise LayoutFileError(
            f"{source}: [episode].folder_glob {folder_glob!r} must be a pattern below each ROOT (no '..', not absolute)"
        )
    return Layout(
        robot_type=str(data["robot_type"]),
        reference_frame=str(data["reference_frame"]),
        licence=str(data["licence"]),
        folder_glob=folder_glob,
        files=names,
        optional_files=optional,
        source_fps=source_fps,
        target_fps=target_fps,
        max_gap_source_frames=max_gap,
        frame_timestamps=frame_timestamps,
        camera_pose=camera_pose,
        calib=calib,
        hands=hands,
        subtasks=subtasks,
        meta=meta,
        canonical=json.dumps(data, sort_keys=True),
        source_file=source,
    )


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
        return 2 * float(np.arctan(self.height / (2 * self.fy))), 2 * float(np.arctan(self.width / (2 * self.fx)))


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
