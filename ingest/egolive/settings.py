"""EgoLive ingest settings: the file layout (`settings.toml`), merged under a user's `--settings FILE`.

THIS LAYOUT IS THE PROJECT'S ASSUMPTION, NOT EgoLive's PUBLISHED FORMAT: EgoLive has not published
its containers, folder layout, key names, dtypes or pose conventions (reference/ego_formats.md §2.3).
Every name comes from the shipped `settings.toml` (invented after §2.2 and the placeholder of §4.2),
so adapting to the real release means editing one data file. This module turns the merged file into a
typed `Layout`; `ingest.egolive.layout` reads an episode folder through it.
"""

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import Range, check_choice, load_settings, unit_quaternion_pose
from ingest.egolive.errors import LayoutFileError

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


SHIPPED_LAYOUT = Path(__file__).with_name("settings.toml")
# The range of every numeric key (`core.settings.check_ranges`; first matching pattern); settings.toml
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
    check_choice(value, sorted(UNIT_NS), where, LayoutFileError)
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
    """The shipped settings.toml, with the user's file (if any) merged over it."""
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
    files, optional = _files(data["files"], source)
    source_fps, target_fps, max_gap = _timing(data["timing"], source)
    frame_timestamps = _frame_timestamps(data["frame_timestamps"], source)
    camera_pose = _camera_pose(data["camera_pose"], source)
    calib = _calib(data["calib"])
    hands = _hands(data["hands"], source)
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
        files=files,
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


def _files(files: dict, source: str) -> tuple[tuple[tuple[str, str], ...], frozenset[str]]:
    """(role, file name) for every role, and the optional roles."""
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
    return names, optional


def _timing(timing: dict, source: str) -> tuple[int, int, float]:
    """(source fps, target fps, max gap in source frames)."""
    source_fps, target_fps = int(timing["source_fps"]), int(timing["target_fps"])
    if source_fps <= 0 or target_fps <= 0:
        raise LayoutFileError(f"{source}: [timing] fps must be positive")
    max_gap = float(timing["max_gap_source_frames"])
    if not max_gap >= 1.0:
        raise LayoutFileError(
            f"{source}: [timing].max_gap_source_frames must be >= 1 (one source period), got {max_gap}"
        )
    return source_fps, target_fps, max_gap


def _frame_timestamps(ft: dict, source: str) -> FrameTimestampsLayout:
    ft_csv = _csv(ft, f"{source}: [frame_timestamps]")
    return FrameTimestampsLayout(
        ft_csv,
        _column(ft["column"], ft_csv, f"{source}: [frame_timestamps].column"),
        _unit(ft["unit"], f"{source}: [frame_timestamps].unit"),
    )


def _camera_pose(cp: dict, source: str) -> CameraPoseLayout:
    cp_csv = _csv(cp, f"{source}: [camera_pose]")
    valid = cp.get("valid", "")
    return CameraPoseLayout(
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


def _calib(c: dict) -> CalibLayout:
    return CalibLayout(
        left=str(c["left"]), right=str(c["right"]), model=str(c["model"]),
        fx=str(c["fx"]), fy=str(c["fy"]), cx=str(c["cx"]), cy=str(c["cy"]),
        distortion=tuple(str(k) for k in c["distortion"]), width=str(c["width"]), height=str(c["height"]),
    )  # fmt: skip


def _hands(h: dict, source: str) -> HandsLayout:
    check_choice(h["frame"], HAND_FRAMES, f"{source}: [hands].frame", LayoutFileError)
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
    return hands
