"""AgiBot World (Alpha / Beta, and the A2D proprio layout) releases → workspace episodes, videos copied,
never re-encoded.

`plan_jobs` indexes a release (extracted folders and/or the Hub's `.tar` shards) and names its episodes
`agibot/<task>-<episode>`; `convert.convert` turns one into an episode.
"""

import logging
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from core.workspace import Workspace, safe_native_id
from ingest.agibot.errors import ReleaseFileError
from ingest.agibot.layout import EpisodeFiles, ReleaseIndex, index_release, load_task_info
from ingest.agibot.settings import AgibotConfig, load_config
from ingest.converter import Converter, EpisodeJob, JobFactory, JobSpec, Option

SOURCE = "agibot"
log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class AgibotJob(EpisodeJob):
    files: EpisodeFiles
    task: dict | None
    config: AgibotConfig


def plan_jobs(
    paths: Iterable[str | Path],
    workspace: Workspace,
    config: AgibotConfig,
    *,
    tasks: set[int] | None = None,
    force: bool = False,
) -> list[EpisodeJob]:
    """One job per episode the release holds (of `tasks`, if given); task_info is read, nothing else."""
    index = index_release([Path(p) for p in paths])
    entries: dict[tuple[int, int], dict] = {}  # (task id, episode id) -> its task_info entry
    task_errors: dict[int, str] = {}
    for task_id, ref in sorted(index.task_info.items()):
        try:
            for eid, entry in load_task_info(ref).items():
                entries[(task_id, eid)] = entry
        except (ValueError, KeyError, TypeError, OverflowError) as exc:
            task_errors[task_id] = f"{ref.label}: unreadable task_info ({type(exc).__name__}: {exc})"
        except RecursionError:  # json's decoder stops near 1000 levels; a task_info has three
            task_errors[task_id] = f"{ref.label}: unreadable task_info (JSON nested too deeply)"
    specs = [*_episode_specs(index, entries, task_errors, tasks), *_shard_specs(index)]
    _warn_of_absent_tasks(tasks, index)
    return JobFactory(AgibotJob, workspace, force, config=config).make_all(specs)


def _warn_of_absent_tasks(tasks: set[int] | None, index: ReleaseIndex) -> None:
    """`--tasks` naming a task the release does not hold: said, not silently ignored."""
    present = {files.task_id for files in index.episodes.values() if files.task_id is not None}
    absent = sorted(set(tasks or ()) - present)
    if absent:
        log.warning(
            "--tasks: no episode of task %s in the release (its tasks: %s)",
            ", ".join(map(str, absent)),
            ", ".join(map(str, sorted(present))) or "none",
        )


def _episode_specs(
    index: ReleaseIndex, entries: dict[tuple[int, int], dict], task_errors: dict[int, str], tasks: set[int] | None
) -> list[JobSpec]:
    specs = []
    for (_, eid), files in sorted(index.episodes.items(), key=lambda kv: (kv[0][1], kv[0][0] or -1)):
        if files.task_id is None:  # no path named the task: the task_info that lists the episode, if one does
            listed = [task for task, e in entries if e == eid]
            files.task_id = listed[0] if len(listed) == 1 else None
        task_id = files.task_id
        if tasks and task_id not in tasks:
            continue
        episode_id = f"{SOURCE}/{safe_native_id(f'{task_id if task_id is not None else "unknown"}-{eid}')}"
        anchor = (
            files.proprio or next(iter(files.videos.values()), None) or next(iter(files.camera_params.values()), None)
        )
        lost = _unreadable_shard_of(eid, index.unreadable) if not (files.proprio and files.videos) else None
        fields = {
            "also_reads": tuple(ref.label for ref in (*files.videos.values(), *files.camera_params.values())),
            "files": files,
            "task": entries.get((task_id, eid)),
            "planning_error": task_errors.get(task_id) or lost,
        }
        specs.append(JobSpec(anchor.label if anchor else f"episode {eid}", episode_id, fields))
    return specs


def _shard_specs(index: ReleaseIndex) -> list[JobSpec]:
    # A shard that cannot be read at all gets a failure row under its name; the other shards go on.
    specs = [
        JobSpec(tar, f"{SOURCE}/{safe_native_id('unreadable-' + _shard_name(tar))}", _no_episode(planning_error=reason))
        for tar, reason in sorted(index.unreadable.items())
    ]
    # Refused tar members that name no episode still get a failure row, under their shard's name.
    for tar, messages in sorted(index.unsafe_unplaced.items()):
        episode_id = f"{SOURCE}/{safe_native_id('unsafe-' + _shard_name(tar))}"
        specs.append(JobSpec(tar, episode_id, _no_episode(files=EpisodeFiles(None, -1, unsafe_members=messages))))
    return specs


def _no_episode(**fields) -> dict:
    return {"files": EpisodeFiles(None, -1), "task": None, **fields}


def _shard_name(path: str) -> str:
    """A shard (or linked folder) as its kind folder and name: `observations-648650-648650`. The Hub
    names the shards of each kind (observations, proprio_stats, parameters) by the same episode range."""
    path = Path(path)
    return f"{path.parent.name}-{path.stem}" if path.parent.name else path.stem


def _unreadable_shard_of(episode: int, unreadable: dict[str, str]) -> str | None:
    """Why an episode's files are missing, when an unreadable shard's name (the Hub's `<first>-<last>.tar`
    episode range) covers it: the shard's problem, not a camera mapping."""
    for tar, reason in sorted(unreadable.items()):
        if (m := re.fullmatch(r"(\d+)-(\d+)", Path(tar).stem)) and int(m[1]) <= episode <= int(m[2]):
            return f"files of this episode are in a shard that cannot be read: {reason}"
    return None


def _task_ids(text: str) -> set[int]:
    """`--tasks 327,390` as a set of task ids."""
    import argparse

    try:
        return {int(t) for t in text.split(",") if t.strip()}
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated integers, got {text!r}") from None


CONVERTER = Converter.declare(
    __name__,
    planning_failure=ReleaseFileError,
    load_settings=load_config,
    plan=plan_jobs,
    options=(Option("--tasks", "only these task ids (comma separated)", {"metavar": "ID,...", "type": _task_ids}),),
)
