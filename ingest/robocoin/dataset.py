"""Reading the LeRobot v2.1 release layout RoboCOIN publishes (robot_formats.md §2.2).

```
<dataset>/meta/info.json             fps, features, chunks_size, data_path / video_path templates
<dataset>/meta/episodes.jsonl        {"episode_index", "tasks", "length"} per episode
<dataset>/meta/tasks.jsonl           {"task_index", "task"}
<dataset>/data/chunk-XXX/episode_YYYYYY.parquet
<dataset>/videos/chunk-XXX/<video_key>/episode_YYYYYY.mp4
<dataset>/annotations/*.jsonl        RoboCOIN's vocabularies: {"<name>_index", "<name>"} per line
```
"""

import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.paths import PathEscapeError, PathTemplateError, check_path_template, confined, format_path_template
from ingest.errors import InputNotFoundError, git_lfs_pointer
from ingest.robocoin.errors import AnnotationError, DatasetLayoutError

SUPPORTED_VERSIONS = ("v2.0", "v2.1")
DEFAULT_DATA_PATH = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
DEFAULT_VIDEO_PATH = "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4"
DEFAULT_CHUNKS_SIZE = 1000


DATA_FIELDS = ("episode_chunk", "episode_index")  # what this v2.1 reader fills in data_path
VIDEO_FIELDS = (*DATA_FIELDS, "video_key")


def find_datasets(paths: Iterable[str | Path], refused: dict[Path, str] | None = None) -> list[Path]:
    """Every folder holding `meta/info.json` under `paths` (searched recursively, hidden folders skipped).
    A dataset folder that is a link to outside its ROOT is not read: it goes to `refused` (folder -> why)."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise InputNotFoundError(f"{path}: no such folder")
        if not path.is_dir():
            raise DatasetLayoutError(
                "not a folder: give a RoboCOIN dataset folder or a folder holding them", path=str(path)
            )
        base = path.resolve()
        for folder, dirs, _ in os.walk(path):
            here = Path(folder)
            if (here / "meta" / "info.json").is_file():
                found.append(here)
                dirs[:] = []  # a dataset holds no nested datasets; its data/ and videos/ are large
                continue
            dirs[:] = sorted(d for d in dirs if not d.startswith("."))
            for d in dirs:  # os.walk does not follow links: one to a dataset outside ROOT is said so
                link = here / d
                if link.is_symlink() and not link.resolve().is_relative_to(base) and refused is not None:
                    if (link / "meta" / "info.json").is_file():
                        refused[link] = (
                            f"{link} is a link to {link.resolve()}, outside {base}: not read "
                            "(ingest its target as a ROOT of its own)"
                        )
    return sorted(set(found))


def meta_file(root: Path, name: str) -> Path:
    """`root/meta/<name>`, refused when it is a link that leads out of the dataset folder."""
    try:
        return confined(root, f"meta/{name}", f"{root}: meta/{name}")
    except PathEscapeError as exc:
        raise DatasetLayoutError(str(exc), path=str(root / "meta" / name)) from exc


def read_json(path: Path) -> dict:
    if problem := git_lfs_pointer(path):
        raise DatasetLayoutError(problem, path=str(path))
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise DatasetLayoutError("missing file", path=str(path)) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetLayoutError(f"not readable JSON: {exc}", path=str(path)) from exc
    except RecursionError:  # json's decoder stops near 1000 levels; LeRobot's metadata has a handful
        raise DatasetLayoutError("JSON nested too deeply to be LeRobot metadata", path=str(path)) from None
    if not isinstance(data, dict):
        raise DatasetLayoutError("expected a JSON object", path=str(path))
    return data


def read_jsonl(path: Path) -> list[dict]:
    if problem := git_lfs_pointer(path):
        raise DatasetLayoutError(problem, path=str(path))
    try:
        lines = path.read_text().splitlines()
    except FileNotFoundError:
        raise DatasetLayoutError("missing file", path=str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetLayoutError(f"cannot read: {exc}", path=str(path)) from exc
    rows = []
    for number, line in enumerate(lines, start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise DatasetLayoutError(f"line {number} is not JSON: {exc}", path=str(path)) from exc
        except RecursionError:
            raise DatasetLayoutError(f"line {number}: JSON nested too deeply", path=str(path)) from None
        if not isinstance(row, dict):
            raise DatasetLayoutError(f"line {number} is not a JSON object", path=str(path))
        rows.append(row)
    return rows


def read_vocabulary(path: Path, name: str) -> dict[int, str | None]:
    """`{"<name>_index": i, "<name>": text}` lines → {i: text}."""
    vocab: dict[int, str | None] = {}
    for number, row in enumerate(read_jsonl(path), start=1):
        try:
            index = int(row[f"{name}_index"])
            text = row[name]
        except (KeyError, TypeError, ValueError) as exc:
            raise AnnotationError(
                f'line {number}: expected {{"{name}_index": int, "{name}": text}}, got {row}', path=str(path)
            ) from exc
        vocab[index] = None if text is None else str(text)
    return vocab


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
