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
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from core.settings import read_toml
from core.text import printable
from core.video import VideoError
from core.workspace import Workspace, hashed_native_id, safe_native_id, unique_native_ids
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


@dataclass(frozen=True)
class Recorded:
    """What the catalog holds for an episode id: the content hash and input path it was ingested from."""

    content_hash: str | None
    input_path: str | None


class CatalogIds:
    """The catalog rows of the episode ids a run asks about, read in bulk (`prefetch`) and kept; an id
    asked about later is read on its own. Planning reads only these rows, never the whole catalog."""

    COLUMNS: ClassVar[list[str]] = ["content_hash", "input_path", "ingested_at"]  # ingested_at: see _one_row_per_id

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        self.rows: dict[str, Recorded | None] = {}  # None: not in the catalog

    def prefetch(self, ids: Iterable[str]) -> None:
        """Read the rows of those of `ids` not read yet, in one filtered read."""
        missing = [i for i in dict.fromkeys(ids) if i not in self.rows]
        readable = [i for i in missing if _is_utf8(i)]  # the catalog holds UTF-8 ids only
        self.rows.update(dict.fromkeys(missing))
        if not readable:
            return
        table = self.workspace.lookup_episodes(readable, self.COLUMNS)
        found = zip(*(table.column(c).to_pylist() for c in ("episode_id", "content_hash", "input_path")))
        self.rows.update({eid: Recorded(content_hash, path) for eid, content_hash, path in found})

    def get(self, episode_id: str) -> Recorded | None:
        self.prefetch([episode_id])
        return self.rows[episode_id]


class _HeldPaths:
    """A read-only mapping name -> input path whose entries are looked up when asked for (`_path`: the
    path, or None where the catalog holds none): what `unique_native_ids` takes as `held`."""

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and self._path(name) is not None

    def __getitem__(self, name: str) -> str:
        path = self._path(name)
        if path is None:
            raise KeyError(name)
        return path

    def _path(self, name: str) -> str | None:
        raise NotImplementedError


class HeldNatives(_HeldPaths):
    """Native id -> input path of the catalog's episodes of `source` (core.workspace.HeldIds), read per
    id as `unique_native_ids` asks: it asks only for the ids its inputs meet in."""

    def __init__(self, ids: CatalogIds, source: str) -> None:
        self.ids, self.source = ids, source

    def _path(self, name: str) -> str | None:
        recorded = self.ids.get(f"{self.source}/{name}")
        return recorded.input_path if recorded is not None and recorded.input_path else None


class HeldDatasets(_HeldPaths):
    """Dataset name -> an input path of the catalog's episodes `<source>/<name>-<index>` (LeRobot and
    RoboCOIN name a dataset, then its episodes): one key-range read per name asked about."""

    def __init__(self, workspace: Workspace, source: str) -> None:
        self.workspace, self.source = workspace, source
        self.paths: dict[str, str | None] = {}

    def _path(self, name: str) -> str | None:
        if name not in self.paths:
            self.paths[name] = self._read(name) if _is_utf8(name) else None  # the catalog's ids are UTF-8
        return self.paths[name]

    def _read(self, name: str) -> str | None:
        rows = self.workspace.episodes_with_prefix(f"{self.source}/{name}-", ["input_path"])
        ids, paths = rows.column("episode_id").to_pylist(), rows.column("input_path").to_pylist()
        # `<name>-<index>` only (`<name>-x-<index>` is dataset `<name>-x`'s); the last by id, as a dict
        # over the source's rows kept
        held = [p for e, p in zip(ids, paths) if p and e.partition("/")[2].rpartition("-")[0] == name]
        return held[-1] if held else None


@dataclass(frozen=True)
class JobSpec:
    """A job to be made (`JobFactory.make_all`): its input, id and own fields."""

    input_path: str | Path
    episode_id: str
    fields: Mapping[str, Any] = field(default_factory=dict)


class JobFactory:
    """A source's jobs for one run: the workspace, `--force`, the catalog's rows of this run's ids and
    the settings every job shares are given once; each job adds its input, id and own fields.

    A source names its ids in bulk where it can (`prefetch`, `native_ids`, `jobs`): the catalog rows
    of a whole run are then one filtered read."""

    def __init__(self, job_class: type[EpisodeJob], workspace: Workspace, force: bool, **shared) -> None:
        self.job_class, self.shared = job_class, {"workspace": workspace.location, "force": force, **shared}
        self.workspace = workspace
        self.catalog = CatalogIds(workspace)
        self.issued: dict[str, str] = {}  # episode id -> input path, this run

    def prefetch(self, episode_ids: Iterable[str]) -> None:
        """The catalog rows of `episode_ids` (the jobs about to be made), in one read."""
        self.catalog.prefetch(episode_ids)

    def held(self, source: str) -> HeldNatives:
        """Native id -> input path of the catalog's episodes of `source` (see unique_native_ids)."""
        return HeldNatives(self.catalog, source)

    def held_datasets(self, source: str) -> HeldDatasets:
        """Dataset name -> input path, for sources whose ids are `<dataset>-<index>` (see HeldDatasets)."""
        return HeldDatasets(self.workspace, source)

    def native_ids(
        self, source: str, paths: Iterable[Path], label: Callable[[Path], str] = lambda p: p.name
    ) -> dict[Path, str]:
        """`unique_native_ids` against the catalog. The ids the inputs' labels give are read first, in one
        read: they are the ids it hands out unless names meet; any others it hands out, in one more."""
        paths = list(paths)
        self.prefetch(f"{source}/{safe_native_id(label(p))}" for p in paths)
        ids = unique_native_ids(paths, label=label, held=self.held(source))
        self.prefetch(f"{source}/{native}" for native in ids.values())
        return ids

    def distinct_id(self, episode_id: str, input_path: str) -> str:
        """`episode_id`, unless another input has it: given to another input earlier in this run, or held
        in the catalog for an input that is still there (a different file; one no longer there was moved,
        and its episode keeps its id). Then the id with a hash of this input's path, and a warning."""
        rival = self.issued.get(episode_id)
        if rival is None and (recorded := self.catalog.get(episode_id)) is not None:
            path = recorded.input_path
            if path and not _same_input(path, input_path) and os.path.lexists(path):
                rival = path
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
        made unique against each other and the catalog (`native_ids`)."""
        ids = self.native_ids(source, [*inputs, *refused], label=label)
        return [self(path, f"{source}/{ids[path]}", planning_error=refused.get(path)) for path in sorted(ids)]

    def make_all(self, specs: Sequence[JobSpec]) -> list[EpisodeJob]:
        """A job per spec, in order, the catalog rows of their ids read first in one read."""
        self.prefetch(spec.episode_id for spec in specs)
        return [self(spec.input_path, spec.episode_id, **spec.fields) for spec in specs]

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
        recorded = self.catalog.get(episode_id)
        return self.job_class(
            input_path=input_path,
            episode_id=episode_id,
            known_hash=None if recorded is None else recorded.content_hash,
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
