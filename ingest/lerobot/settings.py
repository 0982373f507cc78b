"""The LeRobot robot table, one schema for every robot: per robot_type either the arms of a joint-space
robot (URDF, tool frame, joint of each state/action index, units, gripper) or the pose columns of an
end-effector robot (RoboCOIN's platforms are such entries), and the camera roles.

The table is the shipped `settings.toml` with the RoboCOIN platforms of `ingest/robocoin/settings.toml`
(`SHIPPED`); both document every key. `load_robots(user_file)` merges a user's file over them
(core.settings' rule), robot by robot; `read_robots` is the reader `ingest robocoin` uses on its file.
"""

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import Range, SettingsError, check_ranges, merge, read_toml, shown
from ingest.lerobot.errors import RobotSettingsError, UnknownRobotError
from ingest.lerobot.poses import ROTATIONS, PoseColumns
from schemas import CAMERA_ROLES

SHIPPED_FILE = Path(__file__).with_name("settings.toml")
SHOWN_NAME = "ingest/lerobot/settings.toml"
ROBOCOIN_FILE = Path(__file__).parents[1] / "robocoin" / "settings.toml"
SHIPPED = ((SHIPPED_FILE, SHOWN_NAME), (ROBOCOIN_FILE, "ingest/robocoin/settings.toml"))  # the lerobot table
ARM_NAMES = ("left", "right")
UNITS = {"deg": 0.017453292519943295, "rad": 1.0}  # to radians
POSE_KEYS = ("pose_state", "pose_action", "gripper_state", "gripper_action")
END_EFFECTOR_KEYS = {"arms", "rotation", "reference_frame", *POSE_KEYS}
DEFAULT_KEYS = {"cameras", "licence", *END_EFFECTOR_KEYS}  # what [defaults] gives an end-effector entry
ROBOT_KEYS = {"aliases", "units", "state", "action", "licence", "arm", "cameras", *END_EFFECTOR_KEYS}
TOP_KEYS = ("defaults", "robot")
ARM_KEYS = {"urdf", "tool_frame", "joints", "indices", "names", "gripper"}
GRIPPER_KEYS = {"index", "closed", "open"}
RANGES = {
    "robot.*.arm.*.indices": Range(0, 1000),
    "robot.*.arm.*.gripper.index": Range(0, 1000),
    "robot.*.arm.*.gripper.closed": Range(-100000, 100000),
    "robot.*.arm.*.gripper.open": Range(-100000, 100000),
}
OPEN = ("robot", "robot.*", "robot.*.arm", "robot.*.arm.*", "defaults")  # checked by _parse_robot instead
WHOLE = ("robot.*.cameras", "defaults.cameras")  # a user's cameras table replaces the shipped one


def normalized(name: str) -> str:
    """Case- and separator-insensitive key: "AgiBot-g1" and "agibot_g1" are the same robot."""
    return re.sub(r"[-\s]+", "_", str(name).strip().lower())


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
    # what the dataset calls each joint's value (meta/info.json's names), in `joints` order; None: the
    # joint names themselves. Each dataset name must contain its expected name, ignoring case.
    names: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Robot:
    name: str
    aliases: tuple[str, ...]
    units: str
    state: str
    action: str
    licence: str
    arms: tuple[Arm, ...]  # joint space: one per arm (empty for an end-effector entry)
    cameras: tuple[tuple[str, tuple[str, ...]], ...]  # (role, candidate video keys)
    poses: PoseColumns | None = None  # end effector: the pose columns (no arms)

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
        if robot is not None and (robot.poses is not None or (robot.arms and all(a.urdf for a in robot.arms))):
            return robot
        problem = (
            f"robot_type {robot_type!r} of {info_json} is not in the robots file ({' + '.join(self.files)})"
            if robot is None
            else f"robot {robot.name} has no URDF for " + ", ".join(f"arm.{a.name}" for a in robot.arms if not a.urdf)
            if robot.arms
            else f"robot {robot.name} names no arm and no pose columns"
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
        f"open = o }}, and [robot.{name}.cameras] with {cameras} (roles front, left_wrist, right_wrist); or, for "
        f'end-effector poses, [robot.{name}] with pose_state = "<column>" (and pose_action, gripper_state, '
        f'gripper_action, arms, rotation = "euler_xyz" or "quat_xyzw") instead of arm tables; then '
        f"`activescale ingest lerobot ROOT --settings mine.toml`. State names of this dataset: "
        f"{', '.join(state_names or []) or 'none'}"
    )


def _located(data: dict, folder: Path) -> dict:
    """Each arm's urdf made absolute, relative to the folder of the file that names it."""
    robots = data.get("robot")
    for entry in robots.values() if isinstance(robots, dict) else ():
        arms = entry.get("arm") if isinstance(entry, dict) else None
        for arm in (arms or {}).values() if isinstance(arms, dict) else ():
            if isinstance(arm, dict) and isinstance(arm.get("urdf"), str) and arm["urdf"]:
                arm["urdf"] = str((folder / arm["urdf"]).resolve())
    return data


def _by_alias(base: dict, user: dict, source: str) -> dict:
    """User robot tables keyed by a shipped robot's alias (any spelling) renamed to that robot's key."""
    names = {normalized(a): k for k, e in base.items() for a in _aliases(e)}
    names.update({normalized(k): k for k in base})  # a key wins over another entry's alias
    out: dict[str, Any] = {}
    seen: dict[str, str] = {}
    for key, value in user.items():
        target = names.get(normalized(key), key)
        if target in seen:
            raise RobotSettingsError(f"{source}: [robot.{key}] and [robot.{seen[target]}] name the same robot")
        if not isinstance(value, dict):
            raise RobotSettingsError(f"{source}: robot.{key} must be a table")
        seen[target], out[target] = key, value
    return out


def _aliases(entry: Any) -> list[str]:
    aliases = entry.get("aliases", []) if isinstance(entry, dict) else []
    aliases = [aliases] if isinstance(aliases, str) else aliases
    return [a for a in aliases if isinstance(a, str)] if isinstance(aliases, list) else []


def user_tables(data: dict, source: str) -> dict:
    """A user's file (already read): only [defaults] and [robot.<robot_type>] tables."""
    if unknown := sorted(set(data) - set(TOP_KEYS)):
        raise RobotSettingsError(f"{source}: unknown top-level keys {unknown}; use [defaults] and [robot.<robot_type>]")
    for table in TOP_KEYS:
        if not isinstance(data.get(table, {}), dict):
            raise RobotSettingsError(f"{source}: {table} must be a table ([{table}] or [{table}.<robot_type>])")
    return data


def load_robots(user_file: str | Path | None = None) -> Robots:
    """The lerobot table (SHIPPED), with `user_file` (if any) merged over it."""
    if user_file is None:
        return read_robots(SHIPPED)
    user = user_tables(read_toml(user_file, RobotSettingsError, "robots file"), str(user_file))
    return read_robots(SHIPPED, _located(user, Path(user_file).parent), str(user_file))


def read_robots(shipped: tuple[tuple[Path, str], ...], user: dict | None = None, source: str = "") -> Robots:
    """The shipped files' tables (path, name shown) in order, then `user`'s (named `source`) merged over
    them; every entry checked. Raises `RobotSettingsError`."""
    data: dict[str, Any] = {"defaults": {}, "robot": {}}
    files = []
    for path, shown_name in shipped:
        tables = user_tables(_located(read_toml(path, RobotSettingsError, "robots file"), path.parent), shown_name)
        data = {k: {**data[k], **tables.get(k, {})} for k in TOP_KEYS}
        files.append(shown_name)
    if user is not None:
        user = {**user, "robot": _by_alias(data["robot"], user.get("robot", {}), source)}
        try:
            data = merge(data, user, whole=WHOLE, open_tables=OPEN)
        except SettingsError as exc:
            raise RobotSettingsError(f"{source}: {exc}") from exc
        files.append(source)
    check_ranges(data, RANGES, label=f"robots file {source or files[-1]}", error=RobotSettingsError)
    where = " + ".join(files)
    if unknown := sorted(set(data["defaults"]) - DEFAULT_KEYS):
        raise RobotSettingsError(f"{where}: unknown keys in [defaults]: {unknown}; allowed: {sorted(DEFAULT_KEYS)}")
    entries = tuple(_parse_robot(name, entry, data["defaults"], where) for name, entry in data["robot"].items())
    names: dict[str, str] = {}
    for robot in entries:
        for alias in (robot.name, *robot.aliases):
            if (other := names.setdefault(normalized(alias), robot.name)) != robot.name:
                raise RobotSettingsError(f"{where}: {alias!r} names both robot {other} and {robot.name}")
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


def _parse_robot(name: str, entry: Any, defaults: dict, source: str) -> Robot:
    where = f"{source}: [robot.{name}]"
    if not isinstance(entry, dict):
        raise RobotSettingsError(f"{where} must be a table")
    if unknown := sorted(set(entry) - ROBOT_KEYS):
        raise RobotSettingsError(f"{where}: unknown keys {unknown}; allowed: {sorted(ROBOT_KEYS)}")
    if "arm" in entry and (both := sorted(set(entry) & END_EFFECTOR_KEYS)):
        raise RobotSettingsError(
            f"{where}: arm tables (joint space) and {both} (end-effector poses) exclude each other"
        )
    poses = None
    if "arm" not in entry and "pose_state" in {**defaults, **entry}:
        entry = {**defaults, **entry}
        poses = _parse_poses(entry, where)
    units = _text(entry, "units", where, "deg")
    if units not in UNITS:
        raise RobotSettingsError(f'{where}.units = {units!r}: expected "deg" or "rad"')
    arms, cameras = entry.get("arm", {}), entry.get("cameras", {})
    if not isinstance(arms, dict) or set(arms) - set(ARM_NAMES):
        raise RobotSettingsError(f"{where}: arm must hold tables arm.right and/or arm.left, got {shown(arms)}")
    if not isinstance(cameras, dict) or set(cameras) - set(CAMERA_ROLES):
        bad = sorted(set(cameras) - set(CAMERA_ROLES)) if isinstance(cameras, dict) else shown(cameras)
        raise RobotSettingsError(f"{where}.cameras: unknown camera roles {bad}; roles are {list(CAMERA_ROLES)}")
    return Robot(
        name=name,
        aliases=_strings(entry.get("aliases", []), f"{where}.aliases", allow_empty=True),
        units=units,
        state=_text(entry, "state", where, "observation.state"),
        action=_text(entry, "action", where, "action"),
        licence=_text(entry, "licence", where, ""),
        arms=tuple(_parse_arm(a, arms[a], f"{where}.arm.{a}") for a in ARM_NAMES if a in arms),
        cameras=tuple((r, _strings(cameras[r], f"{where}.cameras.{r}")) for r in CAMERA_ROLES if r in cameras),
        poses=poses,
    )


def _parse_poses(entry: dict, where: str) -> PoseColumns:
    """An end-effector entry's columns, with [defaults] already applied."""
    arms = _strings(entry.get("arms", list(ARM_NAMES)), f"{where} arms")
    if not set(arms) <= set(ARM_NAMES) or len(set(arms)) != len(arms):
        raise RobotSettingsError(f"{where}: arms must be distinct names from {list(ARM_NAMES)}, got {list(arms)}")
    columns = {}
    for key in POSE_KEYS:
        if key not in entry:
            raise RobotSettingsError(f"{where}: no {key} (and none in [defaults])")
        columns[key] = _strings(entry[key], f"{where} {key}")[0]
    rotation = _text(entry, "rotation", where, "euler_xyz")
    if rotation not in ROTATIONS:
        raise RobotSettingsError(f"{where}.rotation = {rotation!r}: expected one of {list(ROTATIONS)}")
    return PoseColumns(
        arms=tuple(a for a in ARM_NAMES if a in arms),
        rotation=rotation,
        reference_frame=_text(entry, "reference_frame", where, f"the frame of column {columns['pose_state']}"),
        **columns,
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
    names = _strings(arm["names"], f"{where}.names") if "names" in arm else None
    if names is not None and len(names) != len(joints):
        raise RobotSettingsError(f"{where}: {len(joints)} joints but {len(names)} names")
    return Arm(
        name=name,
        urdf=_text(arm, "urdf", where, "") or None,
        tool_frame=_text(arm, "tool_frame", where, ""),
        joints=joints,
        indices=indices,
        gripper=_parse_gripper(arm["gripper"], f"{where}.gripper") if "gripper" in arm else None,
        names=names,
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
