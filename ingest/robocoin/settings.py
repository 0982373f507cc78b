"""The RoboCOIN platforms file: per embodiment, which video feature is which camera role, which arms
exist and which parquet columns hold the unified end-effector poses and gripper openings.

The shipped `settings.toml` documents every key; `load_platforms(user_file)` merges a user's file
over it, table by table and key by key.
"""

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from core.settings import check_ranges, merge, read_toml
from ingest.robocoin.errors import DatasetLayoutError, PlatformFileError, UnknownPlatformError
from schemas import CAMERA_ROLES
from schemas.names import IMAGE_PREFIX

SHIPPED_FILE = "ingest/robocoin/settings.toml"  # as named to users in error messages
SHIPPED_PLATFORMS = Path(__file__).with_name("settings.toml")
# a user platform entry replaces these tables of the shipped entry whole, so a camera role can be removed
WHOLE_TABLES = ("cameras",)
ARM_NAMES = ("left", "right")
COLUMN_KEYS = ("pose_state", "pose_action", "gripper_state", "gripper_action")
ENTRY_KEYS = {"cameras", "arms", "licence", "aliases", *COLUMN_KEYS}
MISSING_ROBOT_TYPES = {"", "none", "null", "unknown"}
RANGES: dict = {}  # no numeric settings (`core.settings.check_ranges`): a number anywhere in the file is refused


def normalized(name: str) -> str:
    """Case- and separator-insensitive key: "AgiBot-g1" and "agibot_g1" are the same robot."""
    return re.sub(r"[-\s]+", "_", str(name).strip().lower())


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
        what = (
            f"robot_type {robot_type!r} of dataset {dataset} (meta/info.json)"
            if normalized(robot_type or "") not in MISSING_ROBOT_TYPES
            else f"dataset {dataset} has no robot_type in meta/info.json and its folder name matches no entry"
        )
        if normalized(robot_type or "") not in MISSING_ROBOT_TYPES:
            what += " (nor does its folder name)"
        return (
            f"{what} is not in the platforms file ({' + '.join(self.files)}). "
            f'Add a table [platform."{name}"] with cameras = {{ {cameras} }} and arms = ["left", "right"] '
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
                f"[platform.{platform.name}] in a file passed with --settings FILE"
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


def _merge_platform_tables(base: dict, override: dict, source: str) -> dict:
    """Merge `override` entries into `base` by normalized name or alias, so "agibot_g1" updates
    "AgiBot-g1" and a table keyed by an alias ("Unitree_G1_Inspire") updates the entry it names."""
    out = dict(base)
    by_norm = {normalized(alias): k for k, entry in out.items() for alias in _aliases(entry)}
    by_norm.update({normalized(k): k for k in out})  # a key wins over another entry's alias
    seen: dict[str, str] = {}  # target entry -> the override key that named it
    for key, value in override.items():
        target = by_norm.get(normalized(key), key)
        if target in seen:
            raise PlatformFileError(f"{source}: [platform.{key}] and [platform.{seen[target]}] name the same robot")
        seen[target] = key
        if not isinstance(value, dict):
            raise PlatformFileError(f"{source}: platform.{key} must be a table")
        merged = merge(out.get(target, {}), value, whole=WHOLE_TABLES, open_tables=("*",))  # checked by _parse_entry
        if target != key and normalized(key) != normalized(target):  # keyed by an alias: it stays one
            if normalized(key) not in map(normalized, _aliases(merged)):
                merged["aliases"] = [*_aliases(merged), key]
        out[target] = merged
        by_norm.setdefault(normalized(key), target)
    return out


def _aliases(entry: Any) -> list[str]:
    """The aliases an entry table lists (before it is checked: anything else counts as none)."""
    aliases = entry.get("aliases", []) if isinstance(entry, dict) else []
    aliases = [aliases] if isinstance(aliases, str) else aliases
    return [a for a in aliases if isinstance(a, str)] if isinstance(aliases, list) else []


def _strings(value: Any, where: str) -> tuple[str, ...]:
    values = [value] if isinstance(value, str) else value
    if not isinstance(values, list) or not values or not all(isinstance(v, str) and v for v in values):
        raise PlatformFileError(f"{where} must be a non-empty string or list of strings, got {value!r}")
    return tuple(values)


def _parse_entry(name: str, entry: dict, defaults: dict, source: str) -> Platform:
    where = f"{source}: [platform.{name}]"
    unknown = sorted(set(entry) - ENTRY_KEYS)
    if unknown:
        raise PlatformFileError(f"{where}: unknown keys {unknown}; allowed: {sorted(ENTRY_KEYS)}")
    data = {**defaults, **entry}
    cameras = data.get("cameras", {})
    if not isinstance(cameras, dict):
        raise PlatformFileError(f"{where}: cameras must be a table of role = video key")
    bad_roles = sorted(set(cameras) - set(CAMERA_ROLES))
    if bad_roles:
        raise PlatformFileError(f"{where}: unknown camera roles {bad_roles}; roles are {list(CAMERA_ROLES)}")
    arms = _strings(data.get("arms", list(ARM_NAMES)), f"{where} arms")
    if not set(arms) <= set(ARM_NAMES) or len(set(arms)) != len(arms):
        raise PlatformFileError(f"{where}: arms must be distinct names from {list(ARM_NAMES)}, got {list(arms)}")
    columns = {}
    for key in COLUMN_KEYS:
        if key not in data:
            raise PlatformFileError(f"{where}: no {key} (and none in [defaults])")
        columns[key] = _strings(data[key], f"{where} {key}")[0]
    return Platform(
        name=name,
        cameras=tuple(
            (role, _strings(cameras[role], f"{where} cameras.{role}")) for role in CAMERA_ROLES if role in cameras
        ),
        arms=tuple(a for a in ARM_NAMES if a in arms),
        licence=str(data.get("licence", "")),
        aliases=_strings(data["aliases"], f"{where} aliases") if "aliases" in data else (),
        **columns,
    )


def _read(path: Path) -> dict:
    return read_toml(path, PlatformFileError, "platforms file")


def load_platforms(user_file: str | Path | None = None) -> Platforms:
    """The shipped platforms, with `user_file` (if any) merged over them."""
    data = read_toml(SHIPPED_PLATFORMS, PlatformFileError, "platforms file")
    files = [SHIPPED_FILE]
    tables = _merge_platform_tables({}, data.get("platform", {}), SHIPPED_FILE)
    defaults = dict(data.get("defaults", {}))
    source = SHIPPED_FILE
    if user_file is not None:
        user = _read(Path(user_file))
        source = str(user_file)
        check_ranges(user, RANGES, label=f"platforms file {source}", error=PlatformFileError)
        unknown = sorted(set(user) - {"defaults", "platform"})
        if unknown:
            raise PlatformFileError(
                f"{source}: unknown top-level keys {unknown}; use [defaults] and [platform.<robot_type>]"
            )
        for table in ("defaults", "platform"):
            if not isinstance(user.get(table, {}), dict):
                raise PlatformFileError(
                    f"{source}: {table} must be a table ([{table}] or [{table}.<robot_type>]), got {user[table]!r}"
                )
        defaults = merge(defaults, user.get("defaults", {}), whole=WHOLE_TABLES, open_tables=("*",))
        tables = _merge_platform_tables(tables, user.get("platform", {}), source)
        files.append(source)
    bad_defaults = sorted(set(defaults) - ENTRY_KEYS)
    if bad_defaults:
        raise PlatformFileError(f"{source}: unknown keys in [defaults]: {bad_defaults}")
    merged_from = " + ".join(files)
    entries = tuple(_parse_entry(name, entry, defaults, merged_from) for name, entry in tables.items())
    names: dict[str, str] = {}
    for p in entries:
        for alias in (p.name, *p.aliases):
            other = names.setdefault(normalized(alias), p.name)
            if other != p.name:
                raise PlatformFileError(f"{source}: {alias!r} names both platform {other} and {p.name}")
    return Platforms(entries=entries, files=tuple(files))
