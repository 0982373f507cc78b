"""Isaac GR00T's `meta/modality.json` of a shard, and the embodiment tag of each source.

GR00T reads a LeRobot dataset through a hand-written `meta/modality.json`: which slices of
`observation.state` and `action` are which part of the body, which features are the videos, and which
columns hold the language annotations. Export writes it into every shard's `meta/` during assembly,
so the shard record's file digests (and `--check`) cover it:

- `state` / `action`: one group per part of the 23-D layout (schemas.layout), `{start, end,
  original_key}`, the groups partitioning [0, 23) in order;
- `video`: one entry per camera role of the shard, `original_key` its LeRobot feature;
- `annotation`: `human.task_description` from `task_index` (meta/tasks), and, where the shard has
  subtasks, `human.subtask_description`: in a v2.1 shard (the layout GR00T reads) from
  `annotation.human.subtask_description`, which indexes meta/tasks.jsonl as GR00T resolves every
  annotation (export/legacy.py); in a v3.0 shard from `subtask_index` (meta/subtasks.parquet).

`modality_problems` checks a modality.json against the shard's features and columns.
"""

import json
from pathlib import Path
from typing import Any, Final

import schemas
from schemas.names import ACTION_KEY, STATE_KEY, image_key

MODALITY_FILE: Final = "modality.json"  # under a shard's meta/
DEFAULT_EMBODIMENT: Final = "new_embodiment"
# GR00T's pretrained embodiment tags fix their own state/action layouts, none of them ours (AgiBot's
# `agibot_genie1` expects the Genie-1 joint layout): every source is a new embodiment until one is known.
EMBODIMENT_TAGS: Final[dict[str, str]] = {}
TASK_ANNOTATION: Final = "human.task_description"
SUBTASK_ANNOTATION: Final = "human.subtask_description"


def _span(part: slice | int) -> tuple[int, int]:
    return (part.start, part.stop) if isinstance(part, slice) else (part, part + 1)


PARTS: Final[dict[str, tuple[int, int]]] = {
    name: _span(part)
    for name, part in (
        ("left_ee", schemas.LEFT_EE_SLICE),
        ("right_ee", schemas.RIGHT_EE_SLICE),
        ("camera", schemas.CAMERA_SLICE),
        ("left_gripper", schemas.LEFT_GRIPPER),
        ("right_gripper", schemas.RIGHT_GRIPPER),
    )
}


def embodiment_tag(source: str) -> str:
    """The GR00T embodiment tag of a source's shards."""
    return EMBODIMENT_TAGS.get(source, DEFAULT_EMBODIMENT)


def modality(roles: list[str], subtask_column: str | None) -> dict[str, Any]:
    """A shard's modality.json: its camera `roles`, and the column of its subtask annotation (None:
    the shard has no subtask spans)."""

    def groups(key: str) -> dict[str, dict[str, Any]]:
        return {name: {"start": s, "end": e, "original_key": key} for name, (s, e) in PARTS.items()}

    annotation = {TASK_ANNOTATION: {"original_key": "task_index"}}
    if subtask_column is not None:
        annotation[SUBTASK_ANNOTATION] = {"original_key": subtask_column}
    return {
        "state": groups(STATE_KEY),
        "action": groups(ACTION_KEY),
        "video": {role: {"original_key": image_key(role)} for role in roles},
        "annotation": annotation,
    }


def write_modality(meta: Path, roles: list[str], subtask_column: str | None) -> None:
    (meta / MODALITY_FILE).write_text(json.dumps(modality(roles, subtask_column), indent=4))


def modality_problems(spec: Any, features: dict[str, Any], columns: list[str]) -> list[str]:
    """What keeps `spec` (a modality.json) from describing the shard: state/action groups that do not
    partition [0, 23) in order, and keys naming no feature (info.json) or, for annotations, no column."""
    if not isinstance(spec, dict):
        return ["not a JSON object"]
    problems = []
    for group in ("state", "action"):
        entries = _entries(spec, group)
        spans = sorted((v.get("start"), v.get("end")) for v in entries.values() if _ints(v))
        edges = [0] + [e for _, e in spans]
        if len(spans) != len(entries) or [s for s, _ in spans] != edges[:-1] or edges[-1] != schemas.STATE_DIM:
            problems.append(f"{group} groups do not partition [0, {schemas.STATE_DIM}) in order")
    for group, names, kind in (
        ("state", features, "feature"),
        ("action", features, "feature"),
        ("video", features, "feature"),
        ("annotation", columns, "column"),
    ):
        for key, entry in _entries(spec, group).items():
            original = entry.get("original_key", f"{group}.{key}")
            if not isinstance(original, str) or original not in names:
                problems.append(f"{group}.{key}: original_key {original!r} is not a {kind} of the shard")
    return problems


def _entries(spec: dict[str, Any], group: str) -> dict[str, dict[str, Any]]:
    found = spec.get(group)
    if not isinstance(found, dict):
        return {}
    return {str(k): (v if isinstance(v, dict) else {}) for k, v in found.items()}


def _ints(entry: dict[str, Any]) -> bool:
    return all(isinstance(entry.get(k), int) and not isinstance(entry.get(k), bool) for k in ("start", "end"))


def shard_modality_problems(shard: Path, features: dict[str, Any], columns: list[str]) -> list[str]:
    """`modality_problems` of the shard's meta/modality.json, each naming the shard and the file."""
    where = f"{shard.name}: meta/{MODALITY_FILE}"
    try:
        spec = json.loads((shard / "meta" / MODALITY_FILE).read_text())
    except FileNotFoundError:
        return [f"{where} is missing (export writes one per shard, for GR00T)"]
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        return [f"{where}: not valid JSON ({exc})"]
    return [f"{where}: {p}" for p in modality_problems(spec, features, columns)]
