"""Reading a LeRobot dataset of codebase v2.0, v2.1 or v3.0 (lerobot.md §1; robot_formats.md §2.2).

```
v2.x  meta/info.json, meta/episodes.jsonl, meta/tasks.jsonl
      data/chunk-XXX/episode_YYYYYY.parquet           one file per episode
      videos/chunk-XXX/<video_key>/episode_YYYYYY.mp4  one file per camera and episode
v3.0  meta/info.json, meta/episodes/chunk-XXX/file-XXX.parquet (one row per episode), meta/tasks.parquet
      data/chunk-XXX/file-XXX.parquet                  many episodes per file
      videos/<video_key>/chunk-XXX/file-XXX.mp4        many episodes per file, concatenated
```

v3.0 episodes are cut from the concatenated files by their meta/episodes row: `dataset_from_index` /
`dataset_to_index` (frames, end exclusive), `data/chunk_index` / `data/file_index`, and per camera
`videos/<key>/chunk_index`, `file_index`, `from_timestamp`, `to_timestamp` (seconds in that mp4).
Path templates are checked and confined to the dataset folder (core.paths). The file readers here
(`find_datasets`, `meta_file`, `read_json`, `read_jsonl`, `read_vocabulary`) are the ones
`ingest robocoin` reads its LeRobot v2.1 releases with.
"""

import json
import math
import os
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from core.paths import PathEscapeError, PathTemplateError, check_path_template, confined, template_file
from ingest.errors import InputNotFoundError, git_lfs_pointer
from ingest.lerobot.errors import AnnotationError, DatasetLayoutError

VERSIONS = ("v2.0", "v2.1", "v3.0")
TEMPLATES = {
    "v2": (
        "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet",
        "videos/chunk-{episode_chunk:03d}/{video_key}/episode_{episode_index:06d}.mp4",
        ("episode_chunk", "episode_index"),
    ),
    "v3": (
        "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4",
        ("chunk_index", "file_index"),
    ),
}


def find_datasets(
    paths: Iterable[str | Path], refused: dict[Path, str] | None = None, what: str = "LeRobot"
) -> list[Path]:
    """Every folder holding `meta/info.json` under `paths` (searched recursively, hidden folders skipped).
    A dataset folder that is a link to outside its ROOT is not read: it goes to `refused` (folder -> why).
    `what` names the datasets in the message for a ROOT that is not a folder."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise InputNotFoundError(f"{path}: no such folder")
        if not path.is_dir():
            raise DatasetLayoutError(
                f"not a folder: give a {what} dataset folder or a folder holding them", path=str(path)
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


def subtask_spans(indices: np.ndarray, texts: np.ndarray, labelled: np.ndarray) -> list[dict]:
    """One span per contiguous run of frames carrying each labelled index ([N, K] arrays), by start."""
    spans = []
    for index in np.unique(indices[labelled]):
        carrying = indices == index
        present = carrying.any(axis=1).astype(np.int8)
        edges = np.diff(np.concatenate([[0], present, [0]]))
        text = str(texts[carrying][0])
        spans += [
            {"start": int(s), "end": int(e), "text": text}
            for s, e in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))
        ]
    return sorted(spans, key=lambda s: (s["start"], s["end"], s["text"]))


@dataclass(frozen=True)
class Info:
    root: Path
    version: str
    fps: int
    robot_type: str | None
    chunks_size: int
    data_path: str
    video_path: str
    features: dict

    @property
    def v3(self) -> bool:
        return self.version.startswith("v3")

    def video_keys(self) -> list[str]:
        return [k for k, f in self.features.items() if isinstance(f, dict) and f.get("dtype") == "video"]

    def names_of(self, column: str) -> list[str] | None:
        feature = self.features.get(column) or {}
        names = feature.get("names", feature.get("name")) if isinstance(feature, dict) else None
        if isinstance(names, dict):  # {"motors": [...]}
            names = next(iter(names.values()), None)
        return [str(n) for n in names] if isinstance(names, list) else None

    def file(self, template: str, **values) -> Path:
        what = f"{self.root / 'meta' / 'info.json'} path template"
        try:
            return template_file(self.root, template, what, **values)
        except (PathTemplateError, PathEscapeError) as exc:
            raise DatasetLayoutError(str(exc), path=str(self.root / "meta" / "info.json")) from exc


@dataclass(frozen=True)
class VideoSpan:
    key: str
    path: str
    start_s: float | None = None  # None: the whole file is the episode's (v2.x)
    end_s: float | None = None


@dataclass(frozen=True)
class Episode:
    index: int
    length: int | None
    tasks: tuple[str, ...]
    data_file: str
    from_index: int | None  # v3.0: the episode's rows of the data file (global index, end exclusive)
    to_index: int | None
    videos: tuple[VideoSpan, ...]

    def described(self) -> dict:
        return asdict(self)


def _number(info: dict, key: str, path: Path, default=None) -> int:
    raw = info.get(key, default)
    try:
        value = float(raw)
    except (TypeError, ValueError, OverflowError):
        raise DatasetLayoutError(f"{key} is {raw!r}, expected a positive number", path=str(path)) from None
    if not math.isfinite(value) or value <= 0 or abs(value - round(value)) > 1e-6:
        raise DatasetLayoutError(f"{key} is {raw!r}; expected a positive whole number", path=str(path))
    return round(value)


def read_info(root: Path) -> Info:
    path = meta_file(root, "info.json")
    info = read_json(path)
    version = str(info.get("codebase_version", ""))
    if version not in VERSIONS:
        raise DatasetLayoutError(
            f"codebase_version {version or 'missing'}: this converter reads LeRobot {', '.join(VERSIONS)}",
            path=str(path),
        )
    if not isinstance(info.get("features"), dict):
        raise DatasetLayoutError("no features table", path=str(path))
    data_default, video_default, fields = TEMPLATES[version[:2]]
    templates = {}
    for key, default, allowed in (
        ("data_path", data_default, fields),
        ("video_path", video_default, (*fields, "video_key")),
    ):
        try:
            templates[key] = check_path_template(info.get(key) or default, key, allowed)
        except PathTemplateError as exc:
            raise DatasetLayoutError(str(exc), path=str(path)) from exc
    robot_type = info.get("robot_type")
    return Info(
        root=root,
        version=version,
        fps=_number(info, "fps", path),
        robot_type=None if robot_type is None else str(robot_type),
        chunks_size=_number(info, "chunks_size", path, 1000),
        features=info["features"],
        **templates,
    )


def read_episodes(info: Info) -> list[Episode]:
    """Every episode the dataset lists, by index; none is an error (a download cut short)."""
    episodes = _v3_episodes(info) if info.v3 else _v2_episodes(info)
    where = info.root / "meta" / ("episodes" if info.v3 else "episodes.jsonl")
    if not episodes:
        raise DatasetLayoutError("lists no episodes: the dataset is not ingested", path=str(where))
    indices = [e.index for e in episodes]
    if len(set(indices)) != len(indices) or min(indices) < 0:
        raise DatasetLayoutError("episode_index values are negative or repeated", path=str(where))
    return sorted(episodes, key=lambda e: e.index)


def _v2_episodes(info: Info) -> list[Episode]:
    path = meta_file(info.root, "episodes.jsonl")
    out = []
    for number, row in enumerate(read_jsonl(path), start=1):
        try:
            index, length = int(row["episode_index"]), int(row["length"]) if "length" in row else None
        except (KeyError, TypeError, ValueError):
            raise DatasetLayoutError(f"entry {number} has no integer episode_index: {row}", path=str(path)) from None
        chunk = index // info.chunks_size
        tasks = row.get("tasks") or []
        out.append(
            Episode(
                index=index,
                length=length,
                tasks=tuple(map(str, tasks if isinstance(tasks, list) else [tasks])),
                data_file=str(info.file(info.data_path, episode_chunk=chunk, episode_index=index)),
                from_index=None,
                to_index=None,
                videos=tuple(
                    VideoSpan(k, str(info.file(info.video_path, episode_chunk=chunk, episode_index=index, video_key=k)))
                    for k in info.video_keys()
                ),
            )
        )
    return out


def _parquet(path: Path, columns=None) -> pa.Table:
    if problem := git_lfs_pointer(path):
        raise DatasetLayoutError(problem, path=str(path))
    try:
        return pq.read_table(path, columns=columns)
    except FileNotFoundError:
        raise DatasetLayoutError("missing file", path=str(path)) from None
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise DatasetLayoutError(f"not a readable parquet file: {exc}", path=str(path)) from exc


def _v3_episodes(info: Info) -> list[Episode]:
    folder = meta_file(info.root, "episodes")
    files = sorted(p for p in folder.rglob("*.parquet") if p.resolve().is_relative_to(info.root.resolve()))
    out = []
    for path in files:
        table = _parquet(path)
        wanted = [c for c in table.column_names if not c.startswith("stats/")]
        for number, row in enumerate(table.select(wanted).to_pylist()):
            try:
                out.append(_v3_episode(info, row))
            except (KeyError, TypeError, ValueError) as exc:
                raise DatasetLayoutError(f"row {number}: missing or wrong {exc}", path=str(path)) from exc
    return out


def _v3_episode(info: Info, row: dict) -> Episode:
    videos = []
    for key in info.video_keys():
        at = {"chunk_index": int(row[f"videos/{key}/chunk_index"]), "file_index": int(row[f"videos/{key}/file_index"])}
        start, end = float(row[f"videos/{key}/from_timestamp"]), float(row[f"videos/{key}/to_timestamp"])
        if not (math.isfinite(start) and math.isfinite(end) and 0 <= start < end):
            raise ValueError(f"videos/{key} timestamps {start}..{end}")
        videos.append(VideoSpan(key, str(info.file(info.video_path, video_key=key, **at)), start, end))
    tasks = row.get("tasks") or []
    data_at = {"chunk_index": int(row["data/chunk_index"]), "file_index": int(row["data/file_index"])}
    return Episode(
        index=int(row["episode_index"]),
        length=int(row["length"]) if row.get("length") is not None else None,
        tasks=tuple(map(str, tasks if isinstance(tasks, list) else [tasks])),
        data_file=str(info.file(info.data_path, **data_at)),
        from_index=int(row["dataset_from_index"]),
        to_index=int(row["dataset_to_index"]),
        videos=tuple(videos),
    )


def read_rows(info: Info, episode: Episode) -> pa.Table:
    """The episode's frames, in order: the whole v2.x file, or the v3.0 file's rows of this episode."""
    path = Path(episode.data_file)
    table = _parquet(path)
    if info.v3 and "episode_index" in table.column_names:
        column = table.column("episode_index")
        table = table.filter(pc.equal(column, pa.scalar(episode.index, column.type)))
    if info.v3 and "index" in table.column_names and table.num_rows:
        first = table.column("index")[0].as_py()
        if first != episode.from_index or table.num_rows != (episode.to_index or 0) - (episode.from_index or 0):
            raise DatasetLayoutError(
                f"episode {episode.index}: rows {first}.. ({table.num_rows}) of the data file, but meta/episodes "
                f"gives {episode.from_index}..{episode.to_index}",
                path=str(path),
            )
    return table


def read_tasks(info: Info) -> dict[int, str]:
    """task_index → task, from meta/tasks.jsonl (v2.x) or meta/tasks.parquet (v3.0; the task is the
    pandas index LeRobot writes, or a plain `task` column)."""
    if not info.v3:
        path = meta_file(info.root, "tasks.jsonl")
        return (
            {int(r["task_index"]): str(r["task"]) for r in read_jsonl(path) if "task_index" in r and "task" in r}
            if path.is_file()
            else {}
        )
    path = meta_file(info.root, "tasks.parquet")
    if not path.is_file():
        return {}
    table = _parquet(path)
    names = [c for c in ("task", "__index_level_0__") if c in table.column_names]
    if "task_index" not in table.column_names or not names:
        raise DatasetLayoutError(f"expected columns task_index and task, got {table.column_names}", path=str(path))
    return dict(zip(map(int, table.column("task_index").to_pylist()), map(str, table.column(names[0]).to_pylist())))
