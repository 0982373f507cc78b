"""The workspace (ARCHITECTURE.md §3): catalog, frame tables and media of ingested episodes.

A workspace is a local folder or any fsspec URI (`file://`, `memory://`, `s3://…`): every file goes
through its `Storage` (core.storage). Every write is atomic (temporary name, then rename or
move), so a crash leaves either the old file or the new one, never half of one.

The catalog is two Delta Lake tables, `catalog/episodes` and `catalog/failures` (core.catalog): while
ingest runs, finished episodes (and failures) are committed in small batches (`CatalogJournal`), so a
run that was killed keeps every episode it had committed, and a rerun skips exactly those. Delta's
commit protocol keeps concurrent ingests from losing rows; readers read a consistent version, and
any earlier one (`episodes(version=N)`).
"""

import hashlib
import os
import re
import tempfile
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import schemas
from core.catalog import EPISODES_TABLE, FAILURES_TABLE, Catalog, CatalogError, CatalogTable
from core.errors import ActivescaleError
from core.legacy_catalog import LegacyCatalogError
from core.storage import Storage, StorageError, is_uri, local_staged_dir, staging_folder, sweep_stale_staging

DEFAULT_WORKSPACE = "workspace"
EPISODES_REL = EPISODES_TABLE  # a Delta table's folder
FAILURES_REL = FAILURES_TABLE
_ID_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")
NATIVE_ID_MAX = 200  # the longest part after "<source>/"
_UNSAFE_RUN = re.compile(r"[^A-Za-z0-9._-]+")


FailureKey = tuple[str, str | None]  # a failure's (input_path, episode_id); episode None: the whole input


class WorkspaceError(ActivescaleError, RuntimeError):
    """A workspace that is missing, unreadable, or asked to hold an unsafe name."""


def split_episode_id(episode_id: str) -> tuple[str, str]:
    """`<source>/<native id>` → (source, native id); refuses anything that could leave the workspace."""
    parts = episode_id.split("/")
    if len(parts) != 2 or not all(_ID_PART.match(p) for p in parts) or ".." in episode_id:
        raise WorkspaceError(
            f"invalid episode id {episode_id!r}: expected '<source>/<id>' of letters, digits, '.', '_', '-'"
        )
    return parts[0], parts[1]


def safe_native_id(text: str) -> str:
    """A native id made from free text (a file stem, a folder name): unsafe characters become '_'."""
    cleaned = _UNSAFE_RUN.sub("_", text).strip("._-") or "episode"
    return cleaned[:NATIVE_ID_MAX]


def hashed_native_id(native_id: str, text: str) -> str:
    """`native_id` with a short hash of `text` (the input's name or path) appended: `x_y-1a2b3c4d`.
    Deterministic, so a rerun gives the same input the same id."""
    suffix = "-" + hashlib.sha256(text.encode("utf-8", "surrogateescape")).hexdigest()[:8]
    return native_id[: NATIVE_ID_MAX - len(suffix)] + suffix


def _held_by(held_path: str, members: list[int], paths: list[Path]) -> int | None:
    """The member that is (or holds) the input the catalog recorded an id for, if one is."""
    recorded = Path(held_path)
    for i in members:
        if recorded == paths[i] or recorded.is_relative_to(paths[i]):
            return i
    recorded = recorded.resolve()
    return next((i for i in members if recorded.is_relative_to(paths[i].resolve())), None)


class HeldIds(Protocol):
    """What `unique_native_ids` asks of the catalog, for the ids its paths meet in only: is a native id
    held, and for which input path (a dict, or a lookup that reads only the ids asked about)."""

    def __contains__(self, native_id: object, /) -> bool: ...

    def __getitem__(self, native_id: str, /) -> str: ...


def unique_native_ids(
    paths: Iterable[Path], label: Callable[[Path], str] = lambda p: p.name, held: HeldIds | None = None
) -> dict[Path, str]:
    """One native id per path, never shared, from `label(path)` made safe with `safe_native_id`.

    Paths whose labels are equal get their parent folders' names prefixed ("shelf-ep1",
    "kitchen-ep1") until they differ. Ids that still meet — `x y` and `x_y` both become `x_y`, or
    `ep.bag` and `ep.mcap` in one folder share the stem — stay with one path: the one the catalog
    already holds the id for (`held`: native id → its input path), else the only one whose name
    needed no change; every other gets a short hash of its own name appended (`x_y-1a2b3c4d`).
    Linear in the number of paths (a round per parent level used)."""
    paths = list(dict.fromkeys(paths))
    folders = [_folder_names(p) for p in paths]
    labels = [label(p) for p in paths]
    depth = [0] * len(paths)

    def chain(i: int) -> tuple[str, ...]:  # the parent folders' names in use, outermost first
        return folders[i][len(folders[i]) - depth[i] :] if depth[i] else ()

    raws = list(labels)
    names = [safe_native_id(r) for r in raws]
    while True:
        deeper = [i for members in _shared(names).values() for i in _separable(members, raws, folders, depth)]
        if not deeper:
            break
        for i in deeper:
            depth[i] += 1
            raws[i] = "-".join([*chain(i), labels[i]])
            names[i] = safe_native_id(raws[i])
    for name, members in _shared(names).items():
        keeper = _held_by(held[name], members, paths) if held is not None and name in held else None
        clean = [i for i in members if raws[i] == name]
        keeper = keeper if keeper is not None else (clean[0] if len(clean) == 1 else None)
        tails = {i: "/".join([*chain(i), paths[i].name]) for i in members}
        tails_unique = len(set(tails.values())) == len(tails)
        for i in members:
            if i != keeper:
                names[i] = hashed_native_id(name, tails[i] if tails_unique else str(paths[i]))
    return dict(zip(paths, names))


def _shared(names: list[str]) -> dict[str, list[int]]:
    """The ids given to more than one path, with those paths' indices."""
    counts = Counter(names)
    shared: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        if counts[name] > 1:
            shared.setdefault(name, []).append(i)
    return shared


def _separable(members: list[int], raws: list[str], folders: list[tuple[str, ...]], depth: list[int]) -> list[int]:
    """Of paths sharing an id, those that one more parent folder's name could tell apart: equal
    labels in different folders. Names equal only once made safe, or in one folder, never are."""
    same_raw: dict[str, list[int]] = {}
    for i in members:
        same_raw.setdefault(raws[i], []).append(i)
    return [
        i
        for group in same_raw.values()
        if len(group) > 1 and len({folders[i] for i in group}) > 1
        for i in group
        if depth[i] < len(folders[i])
    ]


def _folder_names(path: Path) -> tuple[str, ...]:
    """The names of the folders `path` lies in, outermost first (its anchor, `/`, left out)."""
    parts = path.parts[:-1]
    return parts[1:] if path.anchor else parts


def workspace_location(where: str | os.PathLike[str] | None) -> str | os.PathLike[str]:
    """What `--workspace` gave, else $ACTIVESCALE_WORKSPACE, else ./workspace (a path or a URI)."""
    return where or os.environ.get("ACTIVESCALE_WORKSPACE") or DEFAULT_WORKSPACE


def workspace_root(path: str | os.PathLike[str] | None) -> Path:
    """The local folder of a workspace given as a path (URIs: use `Workspace(...).storage`)."""
    where = workspace_location(path)
    if is_uri(where):
        return Storage.at(where).local_root
    return Path(where)


def _check_local_root(root: Path, given: object) -> None:
    """A local workspace is a folder, or a path where one can be made: not a file, nor under one."""
    origin = "" if given or not os.environ.get("ACTIVESCALE_WORKSPACE") else " (from $ACTIVESCALE_WORKSPACE)"
    for path in (root, *root.parents):
        if path.exists():
            if not path.is_dir():
                what = "is a file" if path == root else f"is under {path}, which is a file"
                raise WorkspaceError(f"workspace {root}{origin} {what}, not a folder: give a workspace folder")
            return


# Local-path helpers (kept for callers that write local files); workspace code uses `Storage`.


def atomic_write_table(table: pa.Table, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(text: str, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


@contextmanager
def staged_dir(final: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces `final` whole, on error it vanishes."""
    with local_staged_dir(Path(final)) as tmp:
        yield tmp


class Workspace:
    """A workspace at a local path or URI (default ./workspace or $ACTIVESCALE_WORKSPACE).

    Local workspaces keep the Path API (`root`, `path(rel)`); code that must also work on other
    filesystems goes through `storage` (or `exists`, `read_table`, `write_table`, `local_path`,
    `staged_dir` here). `uri` is the location as given (for messages); `location` is what re-opens
    the same workspace in another process (jobs carry it).
    """

    def __init__(self, root: str | os.PathLike[str] | Storage | None = None) -> None:
        where = root if isinstance(root, Storage) else workspace_location(root)
        try:
            self.storage = Storage.at(where)
        except StorageError as exc:
            raise WorkspaceError(f"workspace {exc}") from exc
        if self.storage.is_local:
            _check_local_root(self.storage.local_root, given=root)
        self._catalog: Catalog | None = None

    def __repr__(self) -> str:
        return f"Workspace({self.uri!r})"

    @property
    def uri(self) -> str:
        """The location as given (a path or a URI): pass it to jobs so workers re-open this workspace."""
        return self.storage.uri

    @property
    def location(self) -> str:
        """Where another process re-opens this workspace (what jobs carry): the absolute folder for a
        local workspace (a Ray worker's working folder is not the driver's), else the URI."""
        return self.storage.location

    @property
    def is_local(self) -> bool:
        return self.storage.is_local

    @property
    def root(self) -> Path:
        """The local folder; a `WorkspaceError` for a workspace on another filesystem."""
        if not self.storage.is_local:
            raise WorkspaceError(f"workspace {self.uri} is not a local folder: this step reads it through local paths")
        return self.storage.local_root

    def path(self, relpath: str) -> Path:
        """The local path of `relpath` (local workspaces only; elsewhere use `storage` / `local_path`)."""
        return self.root / relpath

    def join(self, relpath: str = "") -> str:
        """Where `relpath` is, for messages (a path or a URI)."""
        return self.storage.join(relpath)

    def _location(self, relpath: str) -> Path | str:
        return self.storage.local_root / relpath if self.is_local else self.join(relpath)

    @property
    def episodes_path(self) -> Path | str:
        return self._location(EPISODES_REL)

    @property
    def failures_path(self) -> Path | str:
        return self._location(FAILURES_REL)

    def frames_relpath(self, episode_id: str) -> str:
        source, native = split_episode_id(episode_id)
        return f"frames/{source}/{native}.parquet"

    def media_relpath(self, episode_id: str) -> str:
        source, native = split_episode_id(episode_id)
        return f"media/{source}/{native}"

    # -- files, whatever the filesystem ---------------------------------------------------------------

    def exists(self, relpath: str) -> bool:
        return self.storage.exists(relpath)

    def read_table(self, relpath: str, **kwargs: Any) -> pa.Table:
        return self.storage.read_table(relpath, **kwargs)

    def write_table(self, table: pa.Table, relpath: str, **kwargs: Any) -> None:
        self.storage.write_table(table, relpath, **kwargs)

    def local_path(self, relpath: str) -> AbstractContextManager[Path]:
        """Context manager: a local file with `relpath`'s bytes (the file itself when local)."""
        return self.storage.local_path(relpath)

    def staged_dir(self, relpath: str) -> AbstractContextManager[Path]:
        """Context manager: a local folder that replaces the folder `relpath` whole on success."""
        return self.storage.staged_dir(relpath)

    @contextmanager
    def scratch(self, name: str) -> Iterator[Path]:
        """A temporary folder for files to be placed into the workspace, removed after the block: in
        the workspace folder when local (placing is a hard link), held there so that a killed run's is
        swept (`sweep_staging`); else in the system's temporary folder."""
        if not self.is_local:
            with tempfile.TemporaryDirectory(prefix=f"activescale-{name}-") as tmp:
                yield Path(tmp)
            return
        self.storage.local_root.mkdir(parents=True, exist_ok=True)
        with staging_folder(self.storage.local_root, f".{name}.") as tmp:
            yield tmp

    def sweep_staging(self, source: str) -> int:
        """Remove what killed runs left of a source's staging folders: the scratch folders and the
        media folders being written (`core.storage.sweep_stale_staging`: none that a live run holds)."""
        if not self.is_local:
            return 0
        root = self.storage.local_root
        return sweep_stale_staging(root) + sweep_stale_staging(root / "media" / source)

    # -- catalog ------------------------------------------------------------------------------------

    @property
    def catalog(self) -> Catalog:
        """The catalog's Delta tables (core.catalog); an older parquet catalog is migrated on first use."""
        if self._catalog is None:
            self._catalog = Catalog(self.storage)
        try:
            self._catalog.migrate()
        except (CatalogError, LegacyCatalogError) as exc:
            raise WorkspaceError(str(exc)) from exc
        return self._catalog

    def _read(
        self, table: CatalogTable, columns: list[str] | None, version: int | None, keys: list[str] | None = None
    ) -> pa.Table:
        try:
            return table.read(columns, version, keys)
        except CatalogError as exc:
            raise WorkspaceError(str(exc)) from exc

    def catalog_version(self) -> int | None:
        """The episodes table's current version (None: nothing ingested yet): what an export records."""
        try:
            return self.catalog.episodes.version()
        except CatalogError as exc:
            raise WorkspaceError(str(exc)) from exc

    def episodes(
        self,
        columns: list[str] | None = None,
        version: int | None = None,
        ids: list[str] | None = None,
        *,
        sort: bool = True,
    ) -> pa.Table:
        """Every catalogued episode, sorted by id; `columns`: only those (with episode_id), read from the
        table's files and nothing else; `version`: the catalog as it was at that version; `ids`: only
        those episodes (the filter is pushed into the scan); `sort=False`: in the files' order (a
        sort of a million rows costs seconds a caller that sorts its own result need not pay)."""
        wanted = None if columns is None else list(dict.fromkeys(["episode_id", *columns]))
        return _one_row_per_id(self._read(self.catalog.episodes, wanted, version, ids), sort)

    def lookup_episodes(self, ids: Iterable[str], columns: list[str]) -> pa.Table:
        """The catalog rows of `ids` (`columns`, with episode_id; one per id, in no order), the filter
        pushed into the scan. The ids it did not find are remembered: a later `compact` of this
        workspace appends their rows without looking for them again (core.catalog's `lookup`)."""
        wanted = list(dict.fromkeys(["episode_id", *columns]))
        try:
            return _one_row_per_id(self.catalog.episodes.lookup(ids, wanted), sort=False)
        except CatalogError as exc:
            raise WorkspaceError(str(exc)) from exc

    def episodes_with_prefix(self, prefix: str, columns: list[str]) -> pa.Table:
        """The catalog rows whose id starts with `prefix` (`columns`, with episode_id), sorted by id:
        a key range pushed into the scan (`"lerobot/"`: one source's episodes)."""
        wanted = list(dict.fromkeys(["episode_id", *columns]))
        try:
            return _one_row_per_id(self.catalog.episodes.read_prefix(prefix, wanted))
        except CatalogError as exc:
            raise WorkspaceError(str(exc)) from exc

    def failures(self) -> pa.Table:
        table = self._read(self.catalog.failures, None, None)
        keys = pa.table({k: pc.fill_null(table.column(k), "") for k in ("episode_id", "input_path")})
        return table.take(pc.sort_indices(keys, sort_keys=[("episode_id", "ascending"), ("input_path", "ascending")]))

    def known_hashes(self) -> dict[str, str]:
        table = self.episodes(columns=["content_hash"])  # two columns: cheap on a catalog of any size
        return dict(zip(table.column("episode_id").to_pylist(), table.column("content_hash").to_pylist()))

    def compact(
        self,
        *,
        rows: Iterable[dict[str, Any]] = (),
        failed: Iterable[dict[str, Any]] = (),
        succeeded_inputs: Iterable[str | FailureKey] = (),
    ) -> None:
        """Commit changes to the catalog: `rows` replace the episodes of their ids (new ids appended),
        `failed` replace the failures of their (input, episode), `succeeded_inputs` forget theirs.

        An input may hold several episodes (a LeRobot v3.0 data file): its failures are kept per
        episode. (input, episode) forgets that episode's failure and the input's own (episode None); a
        bare input path, or (input, None), forgets every failure of the input."""
        rows = list(rows)
        failures = {(f["input_path"], f.get("episode_id")): f for f in failed}  # the last try's
        forget = {(k, None) if isinstance(k, str) else k for k in succeeded_inputs} | set(failures)
        try:
            if rows:
                self.catalog.episodes.upsert(pa.Table.from_pylist(rows, schema=schemas.EPISODE))
            kept = self._drop_failures(forget) if forget else []
            if failures or kept:
                table = pa.Table.from_pylist([*kept, *failures.values()], schema=schemas.FAILURE)
                self.catalog.failures.append(table)
            for table in (self.catalog.episodes, self.catalog.failures):  # both there once anything is written
                table.ensure()
        except CatalogError as exc:
            raise WorkspaceError(str(exc)) from exc

    def _drop_failures(self, forget: set[FailureKey]) -> list[dict[str, Any]]:
        """Delete the failure rows `forget` covers (see `compact`); returns the other rows of the inputs
        whose rows were deleted, to append again (a delete drops every row of an input)."""
        whole = {path for path, episode in forget if episode is None}
        inputs = sorted({path for path, _ in forget if path is not None})
        old = self.catalog.failures.read(keys=inputs).to_pylist() if inputs else []

        def covered(row: dict[str, Any]) -> bool:
            path, episode = row["input_path"], row["episode_id"]
            return path in whole or episode is None or (path, episode) in forget

        touched = {row["input_path"] for row in old if covered(row)}
        self.catalog.failures.delete_keys(touched)
        return [row for row in old if row["input_path"] in touched and not covered(row)]

    def check_writable(self) -> None:
        """A `WorkspaceError` now, before any work, for a local workspace this process cannot write (a
        read-only mount, no permission): a stage that writes fails in one line, not episode by episode."""
        if not self.storage.is_local:
            return
        folder = Path(self.storage.local_root) / "catalog"
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=folder).close()
        except OSError as exc:
            raise WorkspaceError(f"workspace {self.uri} cannot be written ({exc.strerror or exc}): {folder}") from exc

    def upsert_episodes(self, rows: Iterable[dict[str, Any]]) -> None:
        """Add or replace catalog rows by episode id."""
        rows = list(rows)
        if rows:
            self.compact(rows=rows)

    def update_failures(self, failed: Iterable[dict[str, Any]], succeeded_inputs: Iterable[str]) -> None:
        """Record new failures; forget old ones for inputs that now failed again or succeeded."""
        failed, succeeded_inputs = list(failed), list(succeeded_inputs)
        if failed or succeeded_inputs:
            self.compact(failed=failed, succeeded_inputs=succeeded_inputs)

    def journal(self) -> "CatalogJournal":
        return CatalogJournal(self)


def _one_row_per_id(table: pa.Table, sort: bool = True) -> pa.Table:
    """One row per episode id, sorted by it (`sort`; else in the table's order while no id repeats).
    Two ingests that append the same new id at once (Delta lets blind appends through) leave two
    rows: the one ingested last is kept."""
    ids = table.column("episode_id")
    if pc.count_distinct(ids).as_py() == len(ids):
        return table.sort_by("episode_id") if sort else table
    order = [("episode_id", "ascending")]
    if "ingested_at" in table.column_names:
        order.append(("ingested_at", "descending"))
    table = table.sort_by(order)
    values = np.asarray(table.column("episode_id").to_pylist(), dtype=object)
    first = np.concatenate([[True], values[1:] != values[:-1]]) if len(values) else np.zeros(0, bool)
    return table.filter(pa.array(first))


class CatalogJournal:
    """The driver's record of one ingest run: finished episodes and failures are committed to the catalog
    in batches, the first at once, then at most every `FLUSH_SECONDS` or `FLUSH_ROWS` results (each a
    Delta commit), and whatever is left at `compact()`. A run killed in between loses the results of
    at most that long: their episodes are ingested again by a rerun (their files are replaced whole)."""

    FLUSH_SECONDS = 2.0
    FLUSH_ROWS = 256

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        self.rows: dict[str, dict[str, Any]] = {}
        self.failed: dict[FailureKey, dict[str, Any]] = {}  # by (input_path, episode_id)
        self.forget: set[FailureKey] = set()
        self.last_flush = 0.0

    def episode(self, row: dict[str, Any], input_path: str) -> None:
        """An ingested episode (its files are complete): its catalog row; forgets its failures (an
        input holding other episodes keeps theirs)."""
        self.rows[row["episode_id"]] = row
        self._forget((input_path, row["episode_id"]))
        self._maybe_flush()

    def failure(self, row: dict[str, Any]) -> None:
        self.failed[(row["input_path"], row.get("episode_id"))] = row
        self._maybe_flush()

    def skipped(self, input_path: str, episode_id: str | None = None) -> None:
        """An unchanged input (episode): its old failure rows are forgotten at the next commit."""
        self._forget((input_path, episode_id))

    def _forget(self, key: FailureKey) -> None:
        path, episode = key
        for k in [k for k in self.failed if k[0] == path and (episode is None or k[1] in (episode, None))]:
            del self.failed[k]
        self.forget.add(key)

    def _maybe_flush(self) -> None:
        due = time.monotonic() - self.last_flush >= self.FLUSH_SECONDS
        if due or len(self.rows) + len(self.failed) >= self.FLUSH_ROWS:
            self.compact()

    def compact(self, *, always: bool = False) -> None:
        """Commit what this run recorded since the last commit (`always` is kept for callers: a Delta
        catalog has nothing left over from a killed run to merge)."""
        if self.rows or self.failed or self.forget:
            rows, failed, forget = list(self.rows.values()), list(self.failed.values()), self.forget - set(self.failed)
            self.workspace.compact(rows=rows, failed=failed, succeeded_inputs=forget)
            self.rows, self.failed, self.forget = {}, {}, set()
        self.last_flush = time.monotonic()
