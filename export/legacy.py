"""`export lerobot --format v2.1`: a shard as a LeRobot v2.1 dataset, the layout openpi and GR00T read.

The shard writer (export/shard.py) writes the same rows, videos and statistics in either format; this
module holds what differs in v2.1:

- one parquet file and one mp4 per camera per episode, named by `V21_DATA_PATH` / `V21_VIDEO_PATH`
  (chunks of `CHUNKS_SIZE` episodes), each video starting at 0 s (so `--concat-videos` is refused);
- `meta/episodes.jsonl` (index, tasks, length), `meta/episodes_stats.jsonl` (each episode's statistics,
  the values v3.0 keeps in meta/episodes' `stats/*` columns) and `meta/tasks.jsonl`;
- `meta/subtasks.jsonl`: what `subtask_index` indexes (v3.0's meta/subtasks.parquet);
- GR00T resolves every annotation column through meta/tasks.jsonl, so where the shard has subtasks
  tasks.jsonl lists the episode tasks (task_index as in v3.0) and then the subtask texts, and the
  column `SUBTASK_ANNOTATION_COLUMN` indexes those: the frame's subtask, or its episode's task where the
  frame is in no subtask span.

info.json keeps v3.0's features and adds v2.1's `total_chunks` / `total_videos`; meta/stats.json is
written too (v2.1 readers aggregate episodes_stats.jsonl instead; openpi's norm_stats.json and
`--check` read it). LeRobot's own converter (`lerobot.scripts.convert_dataset_v21_to_v30`) turns such a
shard into the v3.0 export's values.
"""

import json
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

from export.features import CHUNKS_SIZE, V21, V21_DATA_PATH, V21_VIDEO_PATH, feature

SUBTASK_ANNOTATION_COLUMN: Final = "annotation.human.subtask_description"
SUBTASK_ANNOTATION_FEATURE: Final = feature("int64", (1,), None)
EPISODES_STATS_FILE: Final = "meta/episodes_stats.jsonl"


def episode_chunk(episode_index: int) -> int:
    return episode_index // CHUNKS_SIZE


def data_file(episode_index: int) -> str:
    """The episode's parquet file, relative to the shard."""
    return V21_DATA_PATH.format(episode_chunk=episode_chunk(episode_index), episode_index=episode_index)


def video_file(key: str, episode_index: int) -> str:
    """The episode's mp4 of camera feature `key`, relative to the shard."""
    return V21_VIDEO_PATH.format(episode_chunk=episode_chunk(episode_index), video_key=key, episode_index=episode_index)


def subtask_annotation(
    task_index: NDArray[np.int64], subtask_index: NDArray[np.int64], tasks: int
) -> NDArray[np.int64]:
    """`SUBTASK_ANNOTATION_COLUMN`: indices into tasks.jsonl, whose first `tasks` lines are the tasks and
    the rest the subtasks in subtask_index order."""
    return np.where(subtask_index >= 0, tasks + subtask_index, task_index).astype(np.int64)


def v21_info(info: dict[str, Any], episodes: int, cameras: int) -> dict[str, Any]:
    """v3.0's info.json as v2.1 states it: its file templates, chunk and video totals, no file sizes."""
    out = {key: value for key, value in info.items() if key not in ("data_files_size_in_mb", "video_files_size_in_mb")}
    out["codebase_version"] = V21
    out["total_chunks"] = episode_chunk(max(episodes - 1, 0)) + 1
    out["total_videos"] = episodes * cameras
    out["data_path"] = V21_DATA_PATH
    out["video_path"] = V21_VIDEO_PATH if cameras else None
    order = ["codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks", "total_videos"]
    order += ["total_chunks", "chunks_size", "fps", "splits", "data_path", "video_path", "features"]
    return {key: out[key] for key in order if key in out} | {k: v for k, v in out.items() if k not in order}


def _jsonl(path: Path, lines: list[dict[str, Any]]) -> None:
    path.write_text("".join(json.dumps(line) + "\n" for line in lines))


def write_v21_meta(
    meta: Path,
    tasks: dict[str, int],
    subtasks: dict[str, int],
    episode_rows: list[dict[str, Any]],
    episode_stats: list[dict[str, dict[str, Any]]],
) -> None:
    """tasks.jsonl (tasks, then subtasks where there are any), subtasks.jsonl, episodes.jsonl and
    episodes_stats.jsonl (`episode_stats`: per episode, feature -> statistic -> values)."""
    task_lines = [{"task_index": i, "task": text} for text, i in tasks.items()]
    task_lines += [{"task_index": len(tasks) + i, "task": text} for text, i in subtasks.items()]
    _jsonl(meta / "tasks.jsonl", task_lines)
    _jsonl(meta / "subtasks.jsonl", [{"subtask_index": i, "subtask": text} for text, i in subtasks.items()])
    _jsonl(
        meta / "episodes.jsonl",
        [{"episode_index": r["episode_index"], "tasks": r["tasks"], "length": r["length"]} for r in episode_rows],
    )
    _jsonl(
        meta / "episodes_stats.jsonl",
        [{"episode_index": r["episode_index"], "stats": s} for r, s in zip(episode_rows, episode_stats, strict=True)],
    )


def v21_tasks(shard: Path) -> dict[int, str]:
    """task_index -> text of a v2.1 shard's meta/tasks.jsonl ({} where it cannot be read)."""
    try:
        lines = (shard / "meta" / "tasks.jsonl").read_text().splitlines()
        return {int(d["task_index"]): str(d["task"]) for d in map(json.loads, filter(None, lines))}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def is_v21(shard: Path) -> bool:
    """Whether the shard's info.json says LeRobot v2.1."""
    try:
        return json.loads((shard / "meta" / "info.json").read_text()).get("codebase_version") == V21
    except (OSError, ValueError, AttributeError):
        return False


def v21_problems(shard: Path, data: Any) -> list[str]:
    """What keeps a v2.1 shard's own tables from describing its data (`data`: its rows, a pyarrow
    table): meta/episodes.jsonl's lengths against each episode's file, and the statistics file's lines."""
    name = shard.name
    try:
        lines = (shard / "meta" / "episodes.jsonl").read_text().splitlines()
        episodes = [json.loads(line) for line in lines if line]
        stats_lines = [line for line in (shard / EPISODES_STATS_FILE).read_text().splitlines() if line]
    except (OSError, ValueError) as exc:
        return [f"{name}: meta/episodes.jsonl or {EPISODES_STATS_FILE} unreadable ({exc})"]
    problems = []
    index = np.asarray(data.column("episode_index"))
    for ep in episodes:
        i, length = ep.get("episode_index"), ep.get("length")
        if not isinstance(i, int) or not isinstance(length, int):
            problems.append(f"{name}: meta/episodes.jsonl: {ep} has no integer episode_index and length")
        elif not (shard / data_file(i)).is_file():
            problems.append(f"{name}: episode {i}: {data_file(i)} is missing")
        elif (rows := int((index == i).sum())) != length:
            problems.append(f"{name}: episode {i}: meta/episodes.jsonl says {length} frames, its rows are {rows}")
    if len(stats_lines) != len(episodes):
        problems.append(f"{name}: {EPISODES_STATS_FILE} has {len(stats_lines)} lines for {len(episodes)} episodes")
    return problems


def v21_stats_as_lerobot(name: str, stats: dict[str, Any], problems: list[str]) -> dict[str, Any]:
    """A v2.1 stats.json as LeRobot's validation takes it. There `count` has one value per dimension of a
    vector feature (GR00T slices every statistic of the state and action by its modality.json parts,
    export/shard.py); LeRobot's shape is (1,). A count of another shape is noted in `problems`."""
    out = {}
    for key, values in stats.items():
        count, mean = values.get("count"), np.asarray(values.get("mean", []))
        if mean.ndim == 1 and isinstance(count, list) and count:
            if len(count) != len(mean) or len(set(count)) != 1:
                problems.append(f"{name}: stats.json {key}.count is {count}; GR00T needs one equal value per dimension")
            values = {**values, "count": count[:1]}
        out[key] = values
    return out


@contextmanager
def lerobot_views(shards: list[Path], problems: list[str]) -> Iterator[dict[Path, Path]]:
    """Each shard as LeRobot 0.6 opens it: a v3.0 shard itself; a v2.1 shard converted by LeRobot's own
    `convert_dataset_v21_to_v30` in a temporary folder, under its own name (its files hard-linked: the
    converter only reads them), removed at the end. A shard the converter rejects is left out, its
    error noted in `problems`."""
    views = {shard: shard for shard in shards if not is_v21(shard)}
    legacy = [shard for shard in shards if is_v21(shard)]
    if not legacy:
        yield views
        return
    with tempfile.TemporaryDirectory(prefix="activescale-check-v21-") as tmp:
        for shard in legacy:
            try:
                views[shard] = _convert(shard, Path(tmp) / shard.name)
            except Exception as exc:  # whatever LeRobot's converter raises is the finding
                why = f"{type(exc).__name__}: {exc}"
                problems.append(f"{shard.name}: LeRobot's convert_dataset_v21_to_v30 fails on it: {why}")
        yield views


def _convert(shard: Path, dest: Path) -> Path:
    import contextlib
    import io
    import logging
    import os
    import shutil

    from lerobot.scripts.convert_dataset_v21_to_v30 import convert_dataset

    shutil.copytree(shard, dest, copy_function=os.link)
    quiet = logging.getLogger("lerobot")  # its info.json warnings name the v2.1 fields it drops: expected
    level, root_level = quiet.level, logging.getLogger().level
    quiet.setLevel(logging.ERROR)
    try:
        with contextlib.redirect_stderr(io.StringIO()):  # its progress bars
            convert_dataset(f"activescale/{shard.name}", root=dest, push_to_hub=False)
    finally:
        quiet.setLevel(level)
        logging.getLogger().setLevel(root_level)
    shutil.rmtree(dest.parent / f"{dest.name}_old", ignore_errors=True)  # the links it moved aside
    return dest
