"""The RoboCOIN platforms: per embodiment, which video feature is which camera role, which arms exist
and which parquet columns hold the unified end-effector poses and gripper openings.

They are end-effector entries of the LeRobot robot table, read by its one reader
(`ingest.lerobot.settings.read_robots`) from the shipped `settings.toml`, which documents every key;
`load_platforms(user_file)` merges a user's file over it, robot by robot and key by key (tables named
[platform.<robot_type>], this file's former spelling, are read as [robot.<robot_type>]). A `Platform`
is the view `ingest robocoin` takes of such an entry.
"""

from dataclasses import dataclass
from pathlib import Path

from core.settings import check_ranges, read_toml
from ingest.lerobot.errors import RobotSettingsError
from ingest.lerobot.poses import PoseColumns
from ingest.lerobot.settings import Robot, normalized, read_robots, user_tables
from ingest.robocoin.errors import DatasetLayoutError, PlatformFileError, UnknownPlatformError
from schemas import CAMERA_ROLES
from schemas.names import IMAGE_PREFIX

__all__ = ["Platform", "Platforms", "camera_keys", "load_platforms", "normalized", "shipped_text"]

SHIPPED_FILE = "ingest/robocoin/settings.toml"  # as named to users in error messages
SHIPPED_PLATFORMS = Path(__file__).with_name("settings.toml")
MISSING_ROBOT_TYPES = {"", "none", "null", "unknown"}
RANGES: dict = {}  # no numeric settings (`core.settings.check_ranges`): a number anywhere in the file is refused
REFERENCE_FRAME = "robocoin_unified (x forward, y left, z up; origin at the robot base or between the feet)"


@dataclass(frozen=True)
class Platform:
    name: str  # the table key in the platforms file
    cameras: tuple[tuple[str, tuple[str, ...]], ...]  # (role, candidate video keys in order)
    arms: tuple[str, ...]
    pose_state: str
    pose_action: str
    gripper_state: str
    gripper_action: str
    licence: str
    aliases: tuple[str, ...]

    def camera_candidates(self) -> dict[str, tuple[str, ...]]:
        return dict(self.cameras)

    def pose_columns(self) -> PoseColumns:
        """What `ingest.lerobot.poses` maps: RoboCOIN's xyz + extrinsic xyz Euler in its unified frame."""
        columns = (self.pose_state, self.pose_action, self.gripper_state, self.gripper_action)
        return PoseColumns(self.arms, *columns, rotation="euler_xyz", reference_frame=REFERENCE_FRAME)


@dataclass(frozen=True)
class Platforms:
    entries: tuple[Platform, ...]
    files: tuple[str, ...]  # shipped file, then the user's (if any), for messages

    def _lookup(self) -> dict[str, Platform]:
        table = {}
        for p in self.entries:
            for name in (p.name, *p.aliases):
                table[normalized(name)] = p
        return table

    def resolve(self, robot_type: str | None, dataset: Path, video_keys: list[str]) -> Platform:
        """The entry for `robot_type`, else (when info.json has none, or one no entry names) for the
        dataset folder name."""
        platform = self.by_robot_type(robot_type) or self.by_folder(dataset)
        if platform is None:
            raise UnknownPlatformError(self._unknown_message(robot_type, dataset, video_keys))
        return platform

    def by_robot_type(self, robot_type: str | None) -> Platform | None:
        return self._lookup().get(normalized(robot_type or ""))

    def by_folder(self, dataset: Path) -> Platform | None:
        """The entry whose name or alias begins the folder name (RoboCOIN's "<Robot>_<task>"), longest first."""
        lookup = self._lookup()
        folder = normalized(dataset.name)
        prefixes = [k for k in lookup if folder == k or folder.startswith(k + "_")]
        return lookup[max(prefixes, key=len)] if prefixes else None

    def _unknown_message(self, robot_type: str | None, dataset: Path, video_keys: list[str]) -> str:
        name = robot_type if normalized(robot_type or "") not in MISSING_ROBOT_TYPES else dataset.name.split("_")[0]
        draft = _draft_cameras(video_keys)
        cameras = ", ".join(f'{role} = "{key}"' for role, key in draft.items()) or f'front = "{IMAGE_PREFIX}<key>"'
        files = " + ".join(self.files)
        what = (
            f"robot_type {robot_type!r} of dataset {dataset} (meta/info.json) names no platform of {files}, "
            "nor does the dataset's folder name"
            if normalized(robot_type or "") not in MISSING_ROBOT_TYPES
            else f"dataset {dataset} has no robot_type in meta/info.json, and its folder name names no platform "
            f"of {files}"
        )
        return (
            f"{what}. "
            f'Add a table [robot."{name}"] with cameras = {{ {cameras} }} and arms = ["left", "right"] '
            f"(optionally pose_state/pose_action/gripper_state/gripper_action column names and licence) to a TOML "
            f"file and pass it with --settings FILE; it is merged over the shipped {SHIPPED_FILE}. "
            f"Video keys of this dataset: {', '.join(video_keys) or 'none'}. "
            f"Known platforms: {', '.join(sorted(p.name for p in self.entries))}"
        )


def camera_keys(platform: Platform, available: list[str], info_json: Path) -> dict[str, str]:
    """role → the dataset's video key for each role the platform maps and the dataset has (the first
    candidate present). A wrist camera the dataset lacks is not exported (`plan_jobs` warns once per
    dataset); without a front camera there is no episode: it is what a policy is conditioned on."""
    out = {}
    for role, candidates in platform.camera_candidates().items():
        key = next((k for k in candidates if k in available), None)
        if key is not None:
            out[role] = key
        elif role == "front":
            raise DatasetLayoutError(
                f"platform {platform.name}: camera front is {' or '.join(candidates)}, but the video features of "
                f"{info_json} are {', '.join(available) or 'none'}; set cameras.front of "
                f"[robot.{platform.name}] in a file passed with --settings FILE"
            )
    return out


def _draft_cameras(video_keys: list[str]) -> dict[str, str]:
    """A first guess of the role of each video key from its name, for the unknown-platform message."""
    draft: dict[str, str] = {}
    for key in video_keys:
        low = key.lower()
        if "depth" in low or "fisheye" in low:
            continue
        if "wrist" in low and "left" in low:
            draft.setdefault("left_wrist", key)
        elif "wrist" in low and "right" in low:
            draft.setdefault("right_wrist", key)
        elif any(w in low for w in ("high", "head", "front", "top")):
            draft.setdefault("front", key)
    return {role: draft[role] for role in CAMERA_ROLES if role in draft}


def shipped_text() -> str:
    return SHIPPED_PLATFORMS.read_text()


def _platform(robot: Robot, where: str) -> Platform:
    """The RoboCOIN view of an end-effector entry (its repr is part of each episode's content hash)."""
    poses = robot.poses
    if poses is None:
        raise PlatformFileError(f"{where}: [robot.{robot.name}] names URDF arms, not pose columns: use ingest lerobot")
    if poses.rotation != "euler_xyz":
        raise PlatformFileError(
            f"{where}: [robot.{robot.name}] rotation = {poses.rotation!r}; RoboCOIN releases hold euler_xyz "
            "(ingest lerobot reads the others)"
        )
    return Platform(
        name=robot.name,
        cameras=robot.cameras,
        arms=poses.arms,
        pose_state=poses.pose_state,
        pose_action=poses.pose_action,
        gripper_state=poses.gripper_state,
        gripper_action=poses.gripper_action,
        licence=robot.licence,
        aliases=robot.aliases,
    )


def _user_file(path: Path) -> dict:
    """A user's platforms file as robot tables: [platform.X] (the former spelling) read as [robot.X]."""
    user = read_toml(path, PlatformFileError, "platforms file")
    source = str(path)
    check_ranges(user, RANGES, label=f"platforms file {source}", error=PlatformFileError)
    unknown = sorted(set(user) - {"defaults", "platform", "robot"})
    if unknown:
        raise PlatformFileError(f"{source}: unknown top-level keys {unknown}; use [defaults] and [robot.<robot_type>]")
    for table in ("defaults", "platform", "robot"):
        if not isinstance(user.get(table, {}), dict):
            raise PlatformFileError(
                f"{source}: {table} must be a table ([{table}] or [{table}.<robot_type>]), got {user[table]!r}"
            )
    robots = dict(user.pop("robot", {}))
    for key, table in user.pop("platform", {}).items():
        if key in robots:
            raise PlatformFileError(f"{source}: [platform.{key}] and [robot.{key}] name the same robot")
        robots[key] = table
    return {**user, "robot": robots} if robots else user


def load_platforms(user_file: str | Path | None = None) -> Platforms:
    """The shipped platforms, with `user_file` (if any) merged over them."""
    shipped = ((SHIPPED_PLATFORMS, SHIPPED_FILE),)
    try:
        if user_file is None:
            robots = read_robots(shipped)
        else:
            user = user_tables(_user_file(Path(user_file)), str(user_file))
            robots = read_robots(shipped, user, str(user_file))
    except RobotSettingsError as exc:
        raise PlatformFileError(str(exc)) from exc
    where = " + ".join(robots.files)
    return Platforms(entries=tuple(_platform(r, where) for r in robots.entries), files=robots.files)
