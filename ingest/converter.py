"""The converter protocol: what every source offers the app, and the one stage function executors run.

A source is a package `ingest/<source>/` whose `__init__.py` defines `CONVERTER`, a `Converter`:
its name and help, its settings file (shipped defaults, `core.settings` merges a user file over
them), the run options its command takes, `plan` (inputs → one `EpisodeJob` per episode, nothing
written) and `convert` (one job → its frame table, media and catalog row). The app lists the sources
of `ingest.SOURCES`, builds `activescale ingest <source>` from each `Converter` and runs `plan`'s jobs
through `ingest_episode` on an executor; a converter knows nothing of executors or the CLI
(datatrove's split between a step and the executor that runs it).
"""

import importlib
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from core.settings import read_toml
from core.text import printable
from core.video import VideoError
from core.workspace import Workspace, hashed_native_id, unique_native_ids
from ingest.errors import IngestError, VideoFileError

log = logging.getLogger(__name__)


@dataclass
class Outcome:
    """What a converter's stage returns for one episode."""

    status: str  # "ingested" | "skipped" (input unchanged since it was ingested)
    episode: dict | None = None  # the catalog row, when ingested


@dataclass(frozen=True, kw_only=True)
class EpisodeJob:
    """One episode's work: plain data, picklable for any executor. A source's job class adds what
    its `convert` needs (settings, located files) and names its source."""

    source: ClassVar[str]  # the package the job class is declared in: ingest.<source>
    input_path: str  # the file or folder failures are reported against
    episode_id: str
    workspace: str  # a path or URI another process re-opens (Workspace.location)
    force: bool = False
    known_hash: str | None = None  # the content hash the catalog has for this episode
    planning_error: str | None = None  # what planning found wrong (e.g. unreadable metadata); the episode fails with it

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls.source = cls.__module__.split(".")[1]

    def describe(self) -> str:
        return f"{self.input_path} (episode {self.episode_id})"

    def unchanged(self, workspace: Workspace, content_hash: str) -> bool:
        """The episode was ingested from these very bytes and is still there: skip it (unless --force)."""
        return (
            not self.force
            and self.known_hash == content_hash
            and workspace.exists(workspace.frames_relpath(self.episode_id))
        )


class JobFactory:
    """A source's jobs for one run: the workspace, `--force`, the catalog's known content hashes and
    the settings every job shares are given once; each job adds its input, id and own fields."""

    def __init__(self, job_class: type[EpisodeJob], workspace: Workspace, force: bool, **shared) -> None:
        self.job_class, self.shared = job_class, {"workspace": workspace.location, "force": force, **shared}
        catalog = workspace.episodes(columns=["content_hash", "input_path"])
        ids = catalog.column("episode_id").to_pylist()
        self.known = dict(zip(ids, catalog.column("content_hash").to_pylist()))
        self.recorded_inputs = dict(zip(ids, catalog.column("input_path").to_pylist()))
        self.issued: dict[str, str] = {}  # episode id -> input path, this run

    def held(self, source: str) -> dict[str, str]:
        """Native id -> input path of the catalog's episodes of `source` (see unique_native_ids)."""
        prefix = f"{source}/"
        return {e[len(prefix) :]: p for e, p in self.recorded_inputs.items() if e.startswith(prefix) and p}

    def distinct_id(self, episode_id: str, input_path: str) -> str:
        """`episode_id`, unless another input has it: given to another input earlier in this run, or held
        in the catalog for an input that is still there (a different file; one no longer there was moved,
        and its episode keeps its id). Then the id with a hash of this input's path, and a warning."""
        rival = self.issued.get(episode_id)
        if rival is None and episode_id in self.recorded_inputs:
            recorded = self.recorded_inputs[episode_id]
            if recorded and not _same_input(recorded, input_path) and os.path.lexists(recorded):
                rival = recorded
        if rival is not None and rival != input_path:
            source, _, native = episode_id.partition("/")
            distinct = f"{source}/{hashed_native_id(native, str(Path(input_path).absolute()))}"
            log.warning(
                "%s: its episode id %s is %s's; ingested as %s",
                printable(input_path),
                episode_id,
                printable(rival),
                distinct,
            )
            episode_id = distinct
        self.issued.setdefault(episode_id, input_path)
        return episode_id

    def jobs(
        self,
        source: str,
        inputs: Sequence[Path],
        refused: Mapping[Path, str],
        label: Callable[[Path], str] = lambda p: p.name,
    ) -> list[EpisodeJob]:
        """One job per input and per refused input (which fails with its reason), ids from `label`
        made unique against each other and the catalog (`core.workspace.unique_native_ids`)."""
        ids = unique_native_ids([*inputs, *refused], label=label, held=self.held(source))
        return [self(path, f"{source}/{ids[path]}", planning_error=refused.get(path)) for path in sorted(ids)]

    def __call__(self, input_path, episode_id: str, *, also_reads: tuple = (), **fields) -> EpisodeJob:
        """`also_reads`: the episode's other files (where its input path is one of several); a name
        among them that is not UTF-8 fails the episode the same way."""
        input_path = str(input_path)
        episode_id = self.distinct_id(episode_id, input_path)
        unnamable = next((str(p) for p in (input_path, *also_reads) if not _is_utf8(str(p))), None)
        if unnamable is not None or not _is_utf8(episode_id):  # the catalog (and LeRobot) store UTF-8 text
            input_path, episode_id = _shown(input_path), _shown(episode_id).replace("\\", "_")
            fields["planning_error"] = (
                f"{_shown(unnamable or input_path)}: the file or folder name is not valid UTF-8 "
                "(shown with \\x escapes); rename it"
            )
        return self.job_class(
            input_path=input_path,
            episode_id=episode_id,
            known_hash=self.known.get(episode_id),
            **self.shared,
            **fields,
        )


def _same_input(recorded: str, input_path: str) -> bool:
    if recorded == input_path:
        return True
    try:
        return Path(recorded).resolve() == Path(input_path).resolve()
    except (OSError, ValueError):
        return False


def _is_utf8(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:  # surrogate escapes: bytes of a name that is not UTF-8 (os.fsdecode)
        return False
    return True


def _shown(text: str) -> str:
    return text.encode("utf-8", "surrogateescape").decode("utf-8", "backslashreplace")


@dataclass(frozen=True)
class Option:
    """A run option of `activescale ingest <source>` (argparse's add_argument, declared as data)."""

    flag: str
    help: str
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def dest(self) -> str:
        return self.kwargs.get("dest", self.flag.lstrip("-").replace("-", "_"))


@dataclass(frozen=True)
class Converter:
    """A source as the app sees it. What it says about itself (help, description, inputs, its settings
    file and the flag names it had before `--settings`, the "nothing found" message) is data in the
    package's `source.toml`; the code it offers is `plan`, `load_settings` and, by convention,
    `ingest.<name>.convert.convert`, imported only where an episode runs."""

    name: str
    help: str  # one line for `activescale ingest --help`
    description: str  # the command's --help text
    inputs_metavar: str
    inputs_help: str
    settings_file: Path  # the shipped defaults; `activescale settings <source>` prints them
    settings_aliases: tuple[str, ...]  # former names of --settings for this source (users' scripts use them)
    load_settings: Callable[[str | Path | None], Any]  # user file (or None) -> the source's typed settings
    plan: Callable[..., list[EpisodeJob]]  # (paths, workspace, settings, *, force, **options) -> jobs
    nothing_found_message: str  # str.format template: {paths} the inputs given, {settings} the loaded settings
    options: tuple[Option, ...] = ()
    video_error: type[IngestError] = VideoFileError  # what a video error that `convert` let through becomes
    planning_failure: type[IngestError] = IngestError  # what a job's `planning_error` is raised as
    # Episodes run side by side on threads when one local worker runs the ingest: worth it where an
    # episode is mostly native encoding (releases the GIL) and its code is thread-safe.
    episodes_in_flight: int = 1

    @classmethod
    def declare(cls, package: str, **code) -> "Converter":
        """The converter of `package` (`ingest.<name>`): its `source.toml` plus the code given."""
        folder = Path(importlib.import_module(package).__file__).parent
        about = read_toml(folder / "source.toml", what="source description")
        return cls(
            name=package.rpartition(".")[2],
            help=about["help"],
            description=about["description"],
            inputs_metavar=about["inputs"]["metavar"],
            inputs_help=about["inputs"]["help"],
            settings_file=folder / about["settings"]["file"],
            settings_aliases=tuple(about["settings"]["former_flags"]),
            nothing_found_message=about["nothing_found"],
            **code,
        )

    def convert(self, job: EpisodeJob) -> Outcome:
        """The stage body of one episode (`ingest.<name>.convert.convert`); raises IngestError."""
        return importlib.import_module(f"ingest.{self.name}.convert").convert(job)

    def nothing_found(self, paths: Sequence[str], settings: Any) -> str:
        return self.nothing_found_message.format(paths=" ".join(map(str, paths)), settings=settings)

    def settings_text(self) -> str:
        return self.settings_file.read_text()


def converter(source: str) -> Converter:
    """The registered converter of `source` (see ingest.SOURCES)."""
    from ingest import SOURCES

    if source not in SOURCES:
        raise KeyError(f"no converter for source {source!r} (known: {', '.join(SOURCES)})")
    return importlib.import_module(f"ingest.{source}").CONVERTER


def ingest_episode(job: EpisodeJob) -> Outcome:
    """The stage every executor runs: a plain function of one episode. Raises an `IngestError` that
    names the file and the episode."""
    spec = converter(job.source)
    try:
        if job.planning_error:
            raise spec.planning_failure(job.planning_error)
        return spec.convert(job)
    except IngestError as exc:
        exc.located(path=job.input_path, episode=job.episode_id)
        raise
    except VideoError as exc:  # a source video that cannot be read, probed or encoded
        raise spec.video_error(str(exc), path=job.input_path, episode=job.episode_id) from exc
