"""openpi's normalization statistics: `openpi/<shard>/norm_stats.json` beside the shards, one per shard.

openpi (π0, π0.5) normalizes with `{"norm_stats": {"state": {mean, std, q01, q99}, "actions": {…}}}`,
read from `assets/<config>/<repo_id>/norm_stats.json`; computing them takes its users hours. Each file
holds the shard's `observation.state` and `action` statistics as `meta/stats.json` has them (masked
values excluded; a dimension with no valid value has zeros), 23 values each, so a user copies the file
instead of running openpi's `compute_norm_stats`. `--check` compares each file with its shard's
stats.json (`norm_stats_problems`).
"""

import json
from pathlib import Path
from typing import Any, Final

import numpy as np

from core.storage import Storage
from schemas.names import ACTION_KEY, STATE_KEY

OPENPI_DIR: Final = "openpi"  # under the export's name folder
NORM_STATS: Final = "norm_stats.json"
OPENPI_STATS: Final = ("mean", "std", "q01", "q99")
PARTS: Final = {"state": STATE_KEY, "actions": ACTION_KEY}  # openpi's key -> the shard's feature


def norm_stats_path(shard: str) -> str:
    """Export-relative path of a shard's norm_stats.json."""
    return f"{OPENPI_DIR}/{shard}/{NORM_STATS}"


def norm_stats(stats: dict[str, Any]) -> dict[str, Any]:
    """openpi's norm_stats.json of a shard, from its stats.json."""
    return {
        "norm_stats": {
            part: {k: [float(v) for v in stats[feature][k]] for k in OPENPI_STATS} for part, feature in PARTS.items()
        }
    }


def write_norm_stats(store: Storage, shards: list[str]) -> None:
    """Each shard's norm_stats.json (from `<shard>/meta/stats.json` in `store`), and those of shards this
    export no longer has removed (only folders holding nothing but the file export writes)."""
    for name in shards:
        stats = json.loads(store.read_text(f"{name}/meta/stats.json"))
        store.write_text(json.dumps(norm_stats(stats), indent=2), norm_stats_path(name))
    for stale in store.listdir(OPENPI_DIR):
        if stale not in shards and store.listdir(f"{OPENPI_DIR}/{stale}") == [NORM_STATS]:
            store.remove(f"{OPENPI_DIR}/{stale}", recursive=True)


def norm_stats_problems(root: Path, shard: Path) -> list[str]:
    """What differs between the export's norm_stats.json of `shard` and the shard's stats.json."""
    rel = norm_stats_path(shard.name)
    try:
        stored = json.loads((root / rel).read_text())["norm_stats"]
    except FileNotFoundError:
        return [f"{rel} is missing (export writes one per shard)"]
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        return [f"{rel}: not openpi's norm_stats.json ({type(exc).__name__}: {exc})"]
    try:
        want = norm_stats(json.loads((shard / "meta" / "stats.json").read_text()))["norm_stats"]
    except (OSError, ValueError, KeyError, TypeError, UnicodeDecodeError):
        return []  # the shard's own check reports its stats.json
    problems = []
    for part, values in want.items():
        for key, expected in values.items():
            got = stored.get(part, {}).get(key) if isinstance(stored.get(part), dict) else None
            if not _equal(got, expected):
                problems.append(f"{rel}: {part}.{key} differs from {shard.name}/meta/stats.json {PARTS[part]}.{key}")
    return problems


def _equal(got: Any, expected: list[float]) -> bool:
    try:
        return bool(np.array_equal(np.asarray(got, dtype=np.float64), np.asarray(expected, dtype=np.float64)))
    except (TypeError, ValueError):
        return False
