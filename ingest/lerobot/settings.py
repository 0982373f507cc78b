"""The LeRobot robots file: per robot_type, the arms (URDF, tool frame, joint of each state/action
index, units, gripper) and the camera roles. The shipped `settings.toml` documents every key;
`load_robots(user_file)` merges a user's file over it (core.settings' rule), robot by robot."""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import Range, SettingsError, check_ranges, merge, read_toml, shown
from ingest.lerobot.errors import RobotSettingsError, UnknownRobotError
from ingest.robocoin.settings import normalized
from schemas import CAMERA_ROLES

SHIPPED_FILE = Path(__file__).with_name("settings.toml")
SHOWN_NAME = "ingest/lerobot/settings.toml"
ARM_NAMES = ("left", "right")
UNITS = {"deg": 0.017453292519943295, "rad": 1.0}  # to radians
ROBOT_KEYS = {"aliases", "units", "state", "action", "licence", "arm", "cameras"}
ARM_KEYS = {"urdf", "tool_frame", "joints", "indices", "gripper"}
GRIPPER_KEYS = {"index", "closed", "open"}
RANGES = {
    "robot.*.arm.*.indices": Range(0, 1000),
    "robot.*.arm.*.gripper.index": Range(0, 1000),
    "robot.*.arm.*.gripper.closed": Range(-100000, 100000),
    "robot.*.arm.*.gripper.open": Range(-100000, 100000),
}
OPEN = ("robot", "robot.*", "robot.*.arm", "robot.*.arm.*")  # checked by _parse_robot instead


@dataclass(frozen=True)
class Gripper:
    index: int
    closed: float
    open: float

    def opening(self, value):
        """0 = closed, 1 = fully open, clipped."""
        return ((value - self.closed) / (self.open - self.closed)).clip(0.0, 1.0)


@dataclass(frozen=True)
class Arm:
    name: str  # left | right: the 23-D slot it fills
    urdf: str | None  # absolute path
    tool_frame: str
    joints: tuple[str, ...]
    indices: tuple[int, ...]
    gripper: Gripper | None


@dataclass(frozen=True)
class Robot:
    name: str
    aliases: tuple[str, ...]
    units: str
    state: str
    action: str
    licence: str
    arms: tuple[Arm, ...]
    cameras: tuple[tuple[str, tuple[str, ...]], ...]  # (role, candidate video keys)

    @property
    def to_radians(self) -> float:
        return UNITS[self.units]


@dataclass(frozen=True)
class Robots:
    entries: tuple[Robot, ...]
    files: tuple[str, ...]

    def find(self, robot_type: str | None) -> Robot | None:
        key = normalized(robot_type or "")
        return next((r for r in self.entries if key in {normalized(n) for n in (r.name, *r.aliases)}), None)

    def resolve(self, robot_type: str | None, info_json: Path, state_names: list[str] | None, video_keys) -> Robot:
        """The entry of `robot_type` with a URDF for every arm, else `UnknownRobotError` saying how to add it."""
        robot = self.find(robot_type)
        if robot is not None and robot.arms and all(a.urdf for a in robot.arms):
            return robot
        problem = (
            f"robot_type {robot_type!r} of {info_json} is not in the robots file ({' + '.join(self.files)})"
            if robot is None
            else f"robot {robot.name} has no URDF for " + ", ".join(f"arm.{a.name}" for a in robot.arms if not a.urdf)
            if robot.arms
            else f"robot {robot.name} names no arm"
        )
        raise UnknownRobotError(f"{problem}. {how_to_add(robot_type, state_names, video_keys)}")

    def describe(self, robot: Robot) -> str:
        return repr(robot)


def how_to_add(robot_type: str | None, state_names: list[str] | None, video_keys) -> str:
    name = robot_type or "<robot_type>"
    joints = ", ".join(f'"{n.removesuffix(".pos")}"' for n in (state_names or [])[:6]) or '"<urdf joint>", ...'
    cameras = ", ".join(f"<role> = {k!r}" for k in video_keys) or "front = 'observation.images.<key>'"
    return (
        f'To add it: `activescale settings lerobot > mine.toml`, add [robot.{name}] with units = "deg" or "rad", '
        f'[robot.{name}.arm.right] with urdf = "<file.urdf>" (relative to mine.toml), tool_frame = "<link>", '
        f"joints = [{joints}] (the URDF joint of each state index) and gripper = {{ index = i, closed = c, "
        f"open = o }}, and [robot.{name}.cameras] with {cameras} (roles front, left_wrist, right_wrist); then "
        f"`activescale ingest lerobot ROOT --settings mine.toml`. State names of this dataset: "
        f"{', '.join(state_names or []) or 'none'}"
    )


def _located(data: dict, folder: Path) -> dict:
    """Each arm's urdf made absolute, relative to the folder of the file that names it."""
    for entry in (data.get("robot") or {}).values():
        arms = entry.get("arm") if isinstance(entry, dict) else None
        for arm in (arms or {}).values() if isinstance(arms, dict) else ():
            if isinstance(arm, dict) and isinstance(arm.get("urdf"), str) and arm["urdf"]:
                arm["urdf"] = str((folder / arm["urdf"]).resolve())
    return data


def _by_alias(base: dict, user: dict, source: str) -> dict:
    """User robot tables keyed by a shipped robot's alias (any spelling) renamed to that robot's key."""
    names = {normalized(a): k for k, e in base.items() for a in (k, *(e.get("aliases") or []))}
    out: dict[str, Any] = {}
    for key, value in user.items():
        target = names.get(normalized(key), key)
        if target in out:
            raise RobotSettingsError(f"{source}: [robot.{key}] names a robot given twice")
        out[target] = value
    return out


def load_robots(user_file: str | Path | None = None) -> Robots:
    """The shipped robots, with `user_file` (if any) merged over them."""
    data = _located(read_toml(SHIPPED_FILE, RobotSettingsError, "robots file"), SHIPPED_FILE.parent)
    files, source = [SHOWN_NAME], SHOWN_NAME
    if user_file is not None:
        source = str(user_file)
        user = _located(read_toml(user_file, RobotSettingsError, "robots file"), Path(user_file).parent)
        if set(user) - {"robot"} or not isinstance(user.get("robot", {}), dict):
            raise RobotSettingsError(f"{source}: only [robot.<robot_type>] tables are allowed, got {sorted(user)}")
        user["robot"] = _by_alias(data["robot"], user.get("robot", {}), source)
        try:
            data = merge(data, user, whole=("robot.*.cameras",), open_tables=OPEN)
        except SettingsError as exc:
            raise RobotSettingsError(f"{source}: {exc}") from exc
        files.append(source)
    check_ranges(data, RANGES, label=f"robots file {source}", error=RobotSettingsError)
    where = " + ".join(files)
    entries = tuple(_parse_robot(name, entry, where) for name, entry in data["robot"].items())
    return Robots(entries=entries, files=tuple(files))


def _strings(value: Any, where: str, allow_empty: bool = False) -> tuple[str, ...]:
    values = [value] if isinstance(value, str) else value
    if not isinstance(values, list) or not all(isinstance(v, str) and v for v in values):
        raise RobotSettingsError(f"{where} must be a string or a list of strings, got {shown(value)}")
    if not values and not allow_empty:
        raise RobotSettingsError(f"{where} must not be empty")
    return tuple(values)


def _text(entry: dict, key: str, where: str, default: str) -> str:
    value = entry.get(key, default)
    if not isinstance(value, str):
        raise RobotSettingsError(f"{where}.{key} = {shown(value)}: expected a string")
    return value


def _parse_robot(name: str, entry: Any, source: str) -> Robot:
    where = f"{source}: [robot.{name}]"
    if not isinstance(entry, dict):
        raise RobotSettingsError(f"{where} must be a table")
    if unknown := sorted(set(entry) - ROBOT_KEYS):
        raise RobotSettingsError(f"{where}: unknown keys {unknown}; allowed: {sorted(ROBOT_KEYS)}")
    units = _text(entry, "units", where, "deg")
    if units not in UNITS:
        raise RobotSettingsError(f'{where}.units = {units!r}: expected "deg" or "rad"')
    arms, cameras = entry.get("arm", {}), entry.get("cameras", {})
    if not isinstance(arms, dict) or set(arms) - set(ARM_NAMES):
        raise RobotSettingsError(f"{where}: arm must hold tables arm.right and/or arm.left, got {shown(arms)}")
    if not isinstance(cameras, dict) or set(cameras) - set(CAMERA_ROLES):
        raise RobotSettingsError(f"{where}.cameras: roles are {list(CAMERA_ROLES)}, got {shown(cameras)}")
    return Robot(
        name=name,
        aliases=_strings(entry.get("aliases", []), f"{where}.aliases", allow_empty=True),
        units=units,
        state=_text(entry, "state", where, "observation.state"),
        action=_text(entry, "action", where, "action"),
        licence=_text(entry, "licence", where, ""),
        arms=tuple(_parse_arm(a, arms[a], f"{where}.arm.{a}") for a in ARM_NAMES if a in arms),
        cameras=tuple((r, _strings(cameras[r], f"{where}.cameras.{r}")) for r in CAMERA_ROLES if r in cameras),
    )


def _integers(value: Any, where: str) -> tuple[int, ...]:
    if not isinstance(value, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise RobotSettingsError(f"{where} must be a list of whole numbers, got {shown(value)}")
    return tuple(value)


def _parse_arm(name: str, arm: Any, where: str) -> Arm:
    if not isinstance(arm, dict) or set(arm) - ARM_KEYS:
        raise RobotSettingsError(f"{where}: expected a table with keys {sorted(ARM_KEYS)}, got {shown(arm)}")
    joints = _strings(arm.get("joints", []), f"{where}.joints")
    indices = _integers(arm["indices"], f"{where}.indices") if "indices" in arm else tuple(range(len(joints)))
    if len(indices) != len(joints):
        raise RobotSettingsError(f"{where}: {len(joints)} joints but {len(indices)} indices")
    return Arm(
        name=name,
        urdf=_text(arm, "urdf", where, "") or None,
        tool_frame=_text(arm, "tool_frame", where, ""),
        joints=joints,
        indices=indices,
        gripper=_parse_gripper(arm["gripper"], f"{where}.gripper") if "gripper" in arm else None,
    )


def _parse_gripper(value: Any, where: str) -> Gripper:
    if not isinstance(value, dict) or set(value) != GRIPPER_KEYS:
        raise RobotSettingsError(f"{where} must be {{ index = i, closed = c, open = o }}, got {shown(value)}")
    index, closed, opened = value["index"], value["closed"], value["open"]
    if not isinstance(index, int) or isinstance(index, bool):
        raise RobotSettingsError(f"{where}.index = {shown(index)}: expected a whole number")
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in (closed, opened)) or closed == opened:
        raise RobotSettingsError(f"{where}: closed and open must be two different numbers, got {closed!r}, {opened!r}")
    return Gripper(index=index, closed=float(closed), open=float(opened))
