"""Reading the LeRobot v2.1 release layout RoboCOIN publishes (robot_formats.md §2.2).

```
<dataset>/meta/info.json             fps, features, chunks_size, data_path / video_path templates
<dataset>/meta/episodes.jsonl        {"episode_index", "tasks", "length"} per episode
<dataset>/meta/tasks.jsonl           {"task_index", "task"}
<dataset>/data/chunk-XXX/episode_YYYYYY.parquet
<dataset>/videos/chunk-XXX/<video_key>/episode_YYYYYY.mp4
<dataset>/annotations/*.jsonl        RoboCOIN's vocabularies: {"<name>_index", "<name>"} per line
```

The files are read by the LeRobot reader (`ingest.lerobot.dataset`), shared with `ingest lerobot`.
"""

import math
from dataclasses import dataclass
from pathlib import Path

from core.paths import PathTemplateError, check_path_template, format_path_template
from ingest.lerobot.dataset import meta_file, read_json, read_jsonl, read_vocabulary
from ingest.robocoin.errors import DatasetLayoutError

__all__ = ["read_info", "read_episodes", "read_json", "read_jsonl", "read_vocabulary", "DatasetInfo"]
SUPPORTED_VERSIONS = ("v2.0", "v2.1")
DEFAULT_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
DEFAULT_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
DEFAULT_CHUNKS_SIZE = 1000


DATA_FIELDS = ("episode_chunk", "episode_index")  # what this v2.1 reader fills in data_path
VIDEO_FIELDS = (*DATA_FIELDS, "video_key")


@dataclass(frozen=True)
class DatasetInfo:
    root: Path
    info: dict
    fps: int
    robot_type: str | None
    chunks_size: int
    data_path: str
    video_path: str

    @property
    def features(self) -> dict:
        return self.info.get("features") or {}

    def video_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if isinstance(f, dict) and f.get("dtype") == "video"]

    def names_of(self, column: str) -> list[str] | None:
        """The per-element names info.json gives a vector column (LeRobot's "names", some use "name")."""
        feature = self.features.get(column) or {}
        names = feature.get("names", feature.get("name"))
        if isinstance(names, dict):  # LeRobot also allows {"motors": [...]}
            names = next(iter(names.values()), None)
        return [str(n) for n in names] if isinstance(names, list) else None

    def _format(self, template: str, **values) -> Path:
        """A file the info.json template names, which must lie inside the dataset folder: an absolute
        template or one climbing out with '..' would read files that are not the dataset's. The template
        holds only LeRobot's fields (core.paths), checked when info.json was read."""
        info = str(self.root / "meta" / "info.json")
        try:
            path = self.root / format_path_template(template, "meta/info.json path template", **values)
        except PathTemplateError as exc:
            raise DatasetLayoutError(str(exc), path=info) from exc
        root = self.root.resolve()
        if not path.resolve().is_relative_to(root):
            raise DatasetLayoutError(
                f"path template {template!r} names {path}, which is outside the dataset folder {root}", path=info
            )
        return path

    def data_file(self, episode_index: int) -> Path:
        return self._format(
            self.data_path, episode_chunk=episode_index // self.chunks_size, episode_index=episode_index
        )

    def video_file(self, video_key: str, episode_index: int) -> Path:
        return self._format(
            self.video_path,
            episode_chunk=episode_index // self.chunks_size,
            episode_index=episode_index,
            video_key=video_key,
        )


def read_info(root: Path) -> DatasetInfo:
    path = meta_file(root, "info.json")
    info = read_json(path)
    version = str(info.get("codebase_version", ""))
    if version not in SUPPORTED_VERSIONS:
        raise DatasetLayoutError(
            f"codebase_version {version or 'missing'}: this converter reads the LeRobot "
            f"{' / '.join(SUPPORTED_VERSIONS)} "
            "release layout RoboCOIN publishes (per-episode parquet and mp4)",
            path=str(path),
        )
    fps_raw = info.get("fps")
    try:
        fps_value = float(fps_raw)
    except (TypeError, ValueError, OverflowError):
        raise DatasetLayoutError(f"fps is {fps_raw!r}, expected a positive number", path=str(path)) from None
    fps = round(fps_value) if math.isfinite(fps_value) else 0  # round(NaN) raises, round(inf) overflows
    if not math.isfinite(fps_value) or fps <= 0 or abs(fps_value - fps) > 1e-6:
        raise DatasetLayoutError(f"fps is {fps_raw!r}; the workspace needs a positive whole fps", path=str(path))
    try:
        chunks_size = int(info.get("chunks_size") or DEFAULT_CHUNKS_SIZE)
    except (TypeError, ValueError, OverflowError):  # int(NaN) is a ValueError, int(inf) an OverflowError
        raise DatasetLayoutError(
            f"chunks_size is {info.get('chunks_size')!r}, expected an integer", path=str(path)
        ) from None
    if chunks_size <= 0:
        raise DatasetLayoutError(f"chunks_size is {chunks_size}, expected > 0", path=str(path))
    if not isinstance(info.get("features"), dict):
        raise DatasetLayoutError("no features table", path=str(path))
    robot_type = info.get("robot_type")
    templates = {}
    for key, default, fields in (
        ("data_path", DEFAULT_DATA_PATH, DATA_FIELDS),
        ("video_path", DEFAULT_VIDEO_PATH, VIDEO_FIELDS),
    ):
        template = info.get(key) or default
        try:
            templates[key] = check_path_template(template, f"{key}", fields)
        except PathTemplateError as exc:  # the whole dataset: its files cannot be named
            raise DatasetLayoutError(str(exc), path=str(path)) from exc
    return DatasetInfo(
        root=root,
        info=info,
        fps=fps,
        robot_type=None if robot_type is None else str(robot_type),
        chunks_size=chunks_size,
        **templates,
    )


def read_episodes(root: Path) -> list[dict]:
    """The lines of `meta/episodes.jsonl`, each with an integer `episode_index`; none is an error (a
    release lists every episode it holds: an empty file is a download cut short)."""
    path = meta_file(root, "episodes.jsonl")
    rows = read_jsonl(path)
    if not rows:
        raise DatasetLayoutError(
            "lists no episodes: the dataset is not ingested (re-download meta/episodes.jsonl)", path=str(path)
        )
    seen = set()
    for number, row in enumerate(rows, start=1):
        try:
            index = int(row["episode_index"])
        except (KeyError, TypeError, ValueError):
            raise DatasetLayoutError(f"entry {number} has no integer episode_index: {row}", path=str(path)) from None
        if index < 0 or index in seen:
            raise DatasetLayoutError(f"entry {number}: episode_index {index} is negative or repeated", path=str(path))
        seen.add(index)
        row["episode_index"] = index
    return rows
