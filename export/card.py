"""A shard's dataset card (`README.md`): LeRobot's card template filled as LeRobot fills it.

The front matter is what `lerobot.datasets.utils.create_lerobot_dataset_card` writes (license, tags
starting with `LeRobot`, `task_categories: [robotics]`, the `configs` entry naming `data/*/*.parquet`),
made with the same huggingface_hub calls from LeRobot's own `card_template.md`: importing
`lerobot.datasets` to call that function would cost every export seconds (it imports torch), so the
tests compare the two cards instead. The body states the source, counts, cameras, the 23-D layout, the
masks and how the shard was made; nothing in it changes between two runs of one export (no date).
"""

import importlib.util
import json
import re
from pathlib import Path
from typing import Any, Final

import schemas
from core import __version__
from export.errors import ExportError
from schemas.manifest import ShardEntry

CARD: Final = "README.md"
OTHER: Final = "other"
# Hugging Face Hub licence identifiers a source's licence text is matched against (after lower-casing
# and joining words with '-'); any other text, no text, or several licences in one shard give `other`.
HUB_LICENSES: Final = frozenset(
    {
        "apache-2.0",
        "mit",
        "bsd-2-clause",
        "bsd-3-clause",
        "gpl-3.0",
        "lgpl-3.0",
        "agpl-3.0",
        "mpl-2.0",
        "cc0-1.0",
        "cc-by-3.0",
        "cc-by-4.0",
        "cc-by-sa-3.0",
        "cc-by-sa-4.0",
        "cc-by-nc-3.0",
        "cc-by-nc-4.0",
        "cc-by-nd-4.0",
        "cc-by-nc-sa-3.0",
        "cc-by-nc-sa-4.0",
        "cc-by-nc-nd-4.0",
        "odc-by",
        "odbl",
        "pddl",
        "cdla-permissive-2.0",
        "openrail",
    }
)


def hub_license(licences: list[str | None]) -> str:
    """The card's `license`: the Hub identifier of the shard's one stated licence, else `other`."""
    stated = {(text or "").strip() for text in licences}
    if len(stated) != 1:
        return OTHER
    key = re.sub(r"[\s_]+", "-", stated.pop().lower())
    return key if key in HUB_LICENSES else OTHER


def _template() -> str:
    """LeRobot's card template, found without importing `lerobot.datasets` (only the `lerobot` package)."""
    spec = importlib.util.find_spec("lerobot")
    locations = list(spec.submodule_search_locations or []) if spec else []
    for location in locations:
        path = Path(location) / "datasets" / "card_template.md"
        if path.is_file():
            return path.read_text()
    raise ExportError("lerobot's datasets/card_template.md is not installed: reinstall lerobot (make setup)")


def _layout() -> str:
    rows = "\n".join(f"| {i} | `{name}` |" for i, name in enumerate(schemas.STATE_NAMES))
    return (
        f"`observation.state` and `action` are {schemas.STATE_DIM}-D, the same layout for every source "
        "(each pose is x, y, z and a quaternion qx, qy, qz, qw):\n\n"
        f"| index | name |\n|---|---|\n{rows}\n"
    )


def _masks(features: dict[str, Any]) -> str:
    masks = {key: feat for key, feat in features.items() if key.startswith("valid.")}
    lines = [
        f"- `{key}` ({feat['dtype']}, shape {feat['shape']}): where `{key.removeprefix('valid.')}` holds a real value"
        for key, feat in masks.items()
    ]
    return (
        "Every value comes with a validity mask; a masked value (false) is a placeholder, left out of "
        "`meta/stats.json`, and should be left out of a loss. The masks are named `valid.*` so that "
        "LeRobot's policies load them but never take them as a state input or an action output:\n\n"
        + "\n".join(lines)
        + "\n"
    )


def _made(options: dict[str, Any]) -> str:
    given = ", ".join(f"`{flag}` {json.dumps(value)}" for flag, value in options.items()) or "none"
    return (
        f"Written by `activescale export lerobot` (activescale {__version__}) from an activescale workspace; "
        f"export options: {given}. Videos are stream-copied from the workspace unless `--resize`, `--fps` or "
        "a clip of `--selection` re-encoded them. `meta/activescale_shard.json` records every file's sha256; "
        "`activescale export lerobot --check` verifies the shard.\n"
    )


def _description(
    entry: ShardEntry, licences: list[str | None], features: dict[str, Any], options: dict[str, Any]
) -> str:
    stated = sorted({text or "" for text in licences})
    licence = "; ".join(f"`{t}`" for t in stated if t) or "none recorded"
    cameras = ", ".join(f"`{c}`" for c in entry["cameras"]) or "none"
    return (
        f"One shard of an activescale mixture: episodes of the source **{entry['source']}** "
        f"(group {entry['group']}, robot type `{entry['robot_type']}`).\n\n"
        f"- **Source:** {entry['source']}\n"
        f"- **Episodes:** {entry['episodes']}\n"
        f"- **Frames:** {entry['frames']}\n"
        f"- **FPS:** {entry['fps']}\n"
        f"- **Cameras:** {cameras}\n"
        f"- **Licence as the source states it:** {licence}\n\n"
        f"### The 23-D layout\n\n{_layout()}\n"
        f"### Masks\n\n{_masks(features)}\n"
        f"### How this shard was made\n\n{_made(options)}"
    )


def card_fields(
    entry: ShardEntry, licences: list[str | None], info: dict[str, Any], options: dict[str, Any]
) -> dict[str, Any]:
    """The keywords of `create_lerobot_dataset_card` for this shard (`tags` beside `LeRobot`, `license`,
    the template's `dataset_description`, and `dataset_structure` as LeRobot writes it from info.json)."""
    return {
        "tags": ["activescale", entry["source"]],
        "license": hub_license(licences),
        "dataset_description": _description(entry, licences, info["features"], options),
        "dataset_structure": f"[meta/info.json](meta/info.json):\n```json\n{json.dumps(info, indent=4)}\n```\n",
    }


def render_card(fields: dict[str, Any]) -> str:
    """The card text: `create_lerobot_dataset_card`'s card data and template, through huggingface_hub."""
    from huggingface_hub import DatasetCard, DatasetCardData

    fields = dict(fields)
    tags = ["LeRobot", *fields.pop("tags")]
    card_data = DatasetCardData(
        license=fields.get("license"),
        tags=tags,
        task_categories=["robotics"],
        configs=[{"config_name": "default", "data_files": "data/*/*.parquet"}],
    )
    return str(DatasetCard.from_template(card_data=card_data, template_str=_template(), **fields))


def write_card(folder: Path, entry: ShardEntry, licences: list[str | None], options: dict[str, Any]) -> None:
    """Write `folder/README.md` for the shard assembled there (its meta/info.json already written)."""
    info = json.loads((folder / "meta" / "info.json").read_text())
    (folder / CARD).write_text(render_card(card_fields(entry, licences, info, options)))
