"""Settings files: a source's shipped TOML defaults with a user file merged over them.

One rule for every source (`activescale settings <source>` prints the defaults, `--settings FILE`
passes a user file):

- Tables merge key by key, at every depth; a value the user gives (a number, a string, an array)
  replaces the shipped one. A user file therefore lists only what differs.
- Tables a source names as *whole* (for RoboCOIN, a platform's `cameras`; patterns like
  `platform.*.cameras`) are replaced by the user's table of that name, so an entry can be removed.

- Every numeric setting has a documented finite range: each source declares a `Ranges` table next
  to its loader (dotted key patterns → `Range`), the shipped TOML's comments state the same ranges,
  and `check_ranges` refuses, before any episode runs, a value that is NaN, infinite or outside its
  range, naming the file, the key, the value and the range.

Poses in settings are `[x, y, z, qx, qy, qz, qw]`; `unit_quaternion_pose` checks every one the same way
(finite, quaternion norm within `QUATERNION_TOLERANCE` of 1) and returns it normalized.
"""

import fnmatch
import math
import reprlib
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import ActivescaleError

QUATERNION_TOLERANCE = 1e-3  # |‖q‖ − 1| allowed in a settings file (values typed by hand, rounded)
MAX_DEPTH = 32  # tables/arrays nested in a settings file (the shipped ones nest 4 deep)
_SHOWN = reprlib.Repr(maxlevel=3, maxstring=80, maxother=80, maxlist=8, maxdict=8)


def shown(value: Any) -> str:
    """A user's value as messages quote it: nesting and length bounded (a value nested thousands deep
    must not exhaust the stack while the error is written)."""
    return _SHOWN.repr(value)


class SettingsError(ActivescaleError):
    """A settings file that is missing, not valid TOML, or holds a value of the wrong kind or range."""


@dataclass(frozen=True)
class Range:
    """The finite interval [lo, hi] a numeric setting (or each number of an array setting) must lie in."""

    lo: float
    hi: float
    unit: str = ""  # shown after the range in messages, e.g. "s", "Hz", "m"

    def __str__(self) -> str:
        return f"[{self.lo:g}, {self.hi:g}]" + (f" {self.unit}" if self.unit else "")


Ranges = Mapping[str, Range]  # dotted key (fnmatch pattern, e.g. "arms.*.base_pose") -> its range


def check_ranges(
    data: dict[str, Any], ranges: Ranges, *, label: str, error: type[ActivescaleError] = SettingsError
) -> None:
    """Every number in `data` (booleans aside; array elements one by one) finite and inside the range
    of the first pattern matching its dotted key; a number at a key with no range is refused too (no
    number is expected there). `label` names the file in the message."""
    pending: list[tuple[str, str, Any]] = [("", "", data)]  # (dotted key, as shown with array indices, value)
    while pending:  # iterative: a deeply nested user value must not exhaust the stack
        key, shown, value = pending.pop()
        if isinstance(value, dict):
            dot = "." if key else ""
            items = [(f"{key}{dot}{k}", f"{shown}{dot}{k}", v) for k, v in value.items()]
            pending.extend(reversed(items))
        elif isinstance(value, list):
            pending.extend(reversed([(key, f"{shown}[{i}]", v) for i, v in enumerate(value)]))
        elif isinstance(value, int | float) and not isinstance(value, bool):
            _check_range(key, shown, value, ranges, label, error)


def _check_range(key: str, shown: str, value: float, ranges: Ranges, label: str, error: type[ActivescaleError]) -> None:
    rule = next((r for pattern, r in ranges.items() if fnmatch.fnmatchcase(key, pattern)), None)
    if rule is None:
        raise error(f"{label}: {shown} = {value!r}: no number is expected here")
    if not (math.isfinite(value) and rule.lo <= value <= rule.hi):
        raise error(
            f"{label}: {shown} = {value!r}: must be a finite number in {rule} "
            "(each key's range: `activescale settings SOURCE`)"
        )


def merge(
    base: dict[str, Any],
    override: dict[str, Any],
    whole: tuple[str, ...] = (),
    open_tables: tuple[str, ...] = (),
    _path: str = "",
) -> dict[str, Any]:
    """`override` merged over `base` by the rule above (`whole`: dotted patterns of replaced tables).

    The shipped file is the schema: a user key must exist there (except inside the `open_tables`
    patterns, whose entries the source validates itself) and hold a value of the shipped value's
    type (an integer may stand for a float). Otherwise `SettingsError` names the key, the value and
    the type expected."""
    out = dict(base)
    for key, value in override.items():
        path = f"{_path}.{key}" if _path else str(key)
        opened = any(fnmatch.fnmatchcase(_path, pattern) for pattern in open_tables)
        if key not in base:
            if not opened:
                known = ", ".join(sorted(map(str, base))) or "none"
                raise SettingsError(f"{path}: unknown key (this table has: {known})")
            out[key] = value
            continue
        shipped = base[key]
        replaced = any(fnmatch.fnmatchcase(path, pattern) for pattern in whole)
        if isinstance(shipped, dict):
            if not isinstance(value, dict):
                raise SettingsError(f"{path} = {shown(value)}: expected a table, like the shipped [{path}]")
            out[key] = value if replaced else merge(shipped, value, whole, open_tables, path)
        elif not opened:
            _check_type(path, value, shipped)
            out[key] = value
        else:
            out[key] = value
    return out


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "a boolean (true/false)"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _check_type(path: str, value: Any, shipped: Any) -> None:
    want, have = _kind(shipped), _kind(value)
    if want == have and not (isinstance(shipped, int) and not isinstance(shipped, bool) and isinstance(value, float)):
        return
    if want == "a number" and isinstance(shipped, int) and isinstance(value, float) and value.is_integer():
        return
    expected = "a whole number" if want == "a number" and isinstance(shipped, int) else want
    raise SettingsError(f"{path} = {shown(value)}: expected {expected} (the shipped value is {shipped!r})")


def check_choice(value: Any, choices: Any, what: str, error: type[ActivescaleError] = SettingsError) -> None:
    """Refuse a value that is not one of `choices`, naming `what` (e.g. "<file>: key") and the choices."""
    if value not in choices:
        raise error(f"{what} must be one of {choices}, got {value!r}")


def read_toml(
    path: str | Path, error: type[ActivescaleError] = SettingsError, what: str = "settings file"
) -> dict[str, Any]:
    """A TOML file as a dict; a missing, unreadable or invalid file raises `error` naming it."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise error(f"{what} not found: {path}") from exc
    except IsADirectoryError as exc:
        raise error(f"{what} {path} is a folder, not a TOML file") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise error(f"{what} {path} cannot be read as UTF-8 text: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{what} {path} is not valid TOML: {exc}") from exc
    except RecursionError as exc:  # tomllib recurses once per nesting level of an array or inline table
        raise error(f"{what} {path} is not a usable settings file: its arrays or tables nest too deeply") from exc
    if _depth(data) > MAX_DEPTH:  # parsed, but every later step (merging, messages) would recurse as deep
        raise error(f"{what} {path} is not a usable settings file: its arrays or tables nest too deeply")
    return data


def _depth(data: Any) -> int:
    """How deep tables and arrays nest in `data` (iteratively: it may be deeper than the stack)."""
    deepest, pending = 0, [(data, 1)]
    while pending:
        value, depth = pending.pop()
        if isinstance(value, dict | list):
            deepest = max(deepest, depth)
            pending.extend((v, depth + 1) for v in (value.values() if isinstance(value, dict) else value))
    return deepest


def load_settings(
    shipped: str | Path,
    user: str | Path | None = None,
    *,
    whole: tuple[str, ...] = (),
    open_tables: tuple[str, ...] = (),
    ranges: Ranges | None = None,
    error: type[ActivescaleError] = SettingsError,
    what: str = "settings file",
) -> tuple[dict[str, Any], str]:
    """The shipped defaults with the user file merged over them, and the label of what was read
    ("default", or the user file's path) for messages and provenance. A wrong key, type or (where
    `ranges` is given) range raises `error` naming the file, the key, the value and what was expected."""
    data = read_toml(shipped, error, what)
    if user is None:
        merged, label = data, "default"
    else:
        try:
            merged, label = merge(data, read_toml(user, error, what), whole, open_tables), str(user)
        except SettingsError as exc:
            raise error(f"{what} {user}: {exc}") from exc
        except RecursionError as exc:
            raise error(f"{what} {user} is not a usable settings file: its tables nest too deeply") from exc
    if ranges is not None:
        check_ranges(merged, ranges, label=f"{what} {user}" if user is not None else f"shipped {what}", error=error)
    return merged, label


def unit_quaternion_pose(value: Any, where: str, error: type[ActivescaleError] = SettingsError) -> tuple[float, ...]:
    """`[x, y, z, qx, qy, qz, qw]` with finite numbers and a unit quaternion (normalized on return)."""
    try:
        pose = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(f"{where} must be [x, y, z, qx, qy, qz, qw], got {shown(value)}") from exc
    if pose.shape != (7,) or not np.all(np.isfinite(pose)):
        raise error(f"{where} must be 7 finite numbers [x, y, z, qx, qy, qz, qw], got {shown(value)}")
    norm = np.linalg.norm(pose[3:])
    if abs(norm - 1.0) > QUATERNION_TOLERANCE:
        raise error(f"{where}: quaternion (xyzw) has norm {norm:.4f}, expected 1 (within {QUATERNION_TOLERANCE})")
    pose[3:] /= norm
    return tuple(float(v) for v in pose)
