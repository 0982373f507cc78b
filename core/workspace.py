"""The workspace (ARCHITECTURE.md §3): catalog, frame tables and media of ingested episodes.

A workspace is a local folder or any fsspec URI (`file://`, `memory://`, `s3://…`): every file goes
through its `Storage` (core.storage). Every write is atomic (temporary name, then rename or
move), so a crash leaves either the old file or the new one, never half of one.

The catalog is `catalog/episodes.parquet` and `catalog/failures.parquet` plus a journal,
`catalog/pending/*.parquet`: while ingest runs, each finished episode (or failure) is written there at
once as a one-row file, and compacted into the two tables every few seconds and at the end. Readers
(`episodes()`, `failures()`, `known_hashes()`) apply pending entries over the tables, so a run that was
killed keeps every episode it had recorded, and a rerun skips exactly those.
"""

import hashlib
import os
import re
import time
import uuid
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import AbstractContextManager, contextmanager
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

import schemas
from core.errors import ActivescaleError
from core.storage import Storage, StorageError, is_uri, local_staged_dir

DEFAULT_WORKSPACE = "workspace"
EPISODES_REL = "catalog/episodes.parquet"
FAILURES_REL = "catalog/failures.parquet"
CATALOG_ROW_GROUP = 4096
PENDING_REL = "catalog/pending"
_INPUT_KEY = b"activescale.input_path"
_ID_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")
NATIVE_ID_MAX = 200  # the longest part after "<source>/"
# What `Workspace._merge` returns: (episodes, failure rows, episodes changed, failures changed, journal entries applied)
Merged = tuple[pa.Table, list[dict[str, Any]], bool, bool, list[str]]
_UNSAFE_RUN = re.compile(r"[^A-Za-z0-9._-]+")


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


def unique_native_ids(
    paths: Iterable[Path], label: Callable[[Path], str] = lambda p: p.name, held: Mapping[str, str] | None = None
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
        keeper = _held_by(held[name], members, paths) if held and name in held else None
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


def _upserted(catalog: pa.Table, upserts: dict[str, dict[str, Any]], columns: list[str] | None) -> pa.Table:
    """`catalog` (sorted by episode id) with `upserts` put in their places, as slices of the table read
    (no copy of it: a catalog of 100,000 episodes is ≈1.5 GB in memory) interleaved with the new rows."""
    new_ids = sorted(upserts)
    added = pa.Table.from_pylist([upserts[i] for i in new_ids], schema=schemas.EPISODE)
    added = added.select(columns) if columns is not None else added
    ids = np.asarray(catalog.column("episode_id").to_pylist(), dtype=object)
    if len(ids) > 1 and not bool(np.all(ids[:-1] < ids[1:])):  # not written by this version: sort it
        kept = catalog.filter(pc.invert(pc.is_in(catalog.column("episode_id"), pa.array(new_ids))))
        return pa.concat_tables([kept, added]).sort_by("episode_id")
    pieces, start = [], 0
    positions = np.searchsorted(ids, np.asarray(new_ids, dtype=object), side="left") if len(ids) else [0] * len(new_ids)
    for k, (new_id, at) in enumerate(zip(new_ids, positions)):
        at = int(at)
        pieces.append(catalog.slice(start, at - start))
        pieces.append(added.slice(k, 1))
        start = at + (1 if at < len(ids) and ids[at] == new_id else 0)  # the old row of that id is replaced
    pieces.append(catalog.slice(start))
    return pa.concat_tables(pieces)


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

    def scratch_dir(self) -> Path | None:
        """A local folder for temporaries to be placed into the workspace (the workspace folder itself when
        local, so placing them is a hard link; None = the system's temporary folder)."""
        if not self.is_local:
            return None
        self.storage.local_root.mkdir(parents=True, exist_ok=True)
        return self.storage.local_root

    # -- catalog ------------------------------------------------------------------------------------

    def _read_catalog(self, relpath: str, schema: pa.Schema, columns: list[str] | None = None) -> pa.Table:
        if columns is not None:
            schema = pa.schema([schema.field(c) for c in columns])
        if not self.storage.exists(relpath):
            return schema.empty_table()
        try:
            return self.storage.read_table(relpath, schema=schema, columns=columns)
        except (pa.ArrowException, OSError) as exc:
            raise WorkspaceError(f"{self.join(relpath)}: unreadable catalog: {exc}") from exc

    def _pending(self) -> list[tuple[str, str, dict[str, Any], str]]:
        """Journal entries not compacted yet, oldest first: (relpath, kind, row, input path)."""
        entries = []
        for rel in self.storage.glob(f"{PENDING_REL}/*.parquet"):
            kind = rel.rsplit(".", 2)[-2]
            if kind not in ("episode", "failure"):
                continue
            schema = schemas.EPISODE if kind == "episode" else schemas.FAILURE
            try:
                table = self.storage.read_table(rel)
                rows = pa.Table.from_pylist(table.to_pylist(), schema=schema).to_pylist()
            except (pa.ArrowException, OSError, KeyError, TypeError, ValueError) as exc:
                raise WorkspaceError(
                    f"{self.join(rel)}: unreadable catalog journal entry (delete it to drop that row): {exc}"
                ) from exc
            if len(rows) != 1:
                raise WorkspaceError(f"{self.join(rel)}: a catalog journal entry holds {len(rows)} rows, expected 1")
            row = rows[0]
            input_path = ((table.schema.metadata or {}).get(_INPUT_KEY) or b"").decode() or row["input_path"]
            entries.append((rel, kind, row, input_path))
        return entries

    @contextmanager
    def _catalog_lock(self, exclusive: bool) -> Iterator[None]:
        """Compactions exclude each other and readers (an advisory lock on catalog/.lock), so two
        ingests into one local workspace never lose a row or read an entry another one is deleting.
        A workspace on an object store has no lock: run one ingest at a time there."""
        if not self.storage.is_local:
            yield
            return
        import fcntl

        handle = self._open_lock(Path(self.storage.local_root) / "catalog" / ".lock", exclusive)
        if handle is None:  # a reader of a workspace it cannot write (a read-only mount): read unlocked
            yield
            return
        with handle:
            fcntl.flock(handle, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def check_writable(self) -> None:
        """A `WorkspaceError` now, before any work, for a local workspace this process cannot write (a
        read-only mount, no permission): a stage that writes fails in one line, not episode by episode."""
        with self._catalog_lock(exclusive=True):
            pass

    def _open_lock(self, path: Path, exclusive: bool) -> TextIO | None:
        """The lock file, opened for appending (created if need be). A writer that cannot open it gets a
        `WorkspaceError`; a reader opens an existing one read-only (a shared lock needs no write access)
        or, where there is none and none can be made, reads without a lock: this process cannot be
        compacting a workspace it cannot write."""
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            return open(path, "a")
        except OSError as exc:
            if exclusive:
                raise WorkspaceError(f"workspace {self.uri} cannot be written ({exc.strerror or exc}): {path}") from exc
        try:
            return open(path)
        except OSError:
            return None

    def _merged(self, **changes: Any) -> Merged:
        with self._catalog_lock(exclusive=False):
            return self._merge(**changes)

    def _merged_columns(self, columns: list[str]) -> pa.Table:
        with self._catalog_lock(exclusive=False):
            return self._merge(columns=columns)[0]

    def _merge(
        self,
        *,
        rows: Iterable[dict[str, Any]] = (),
        failed: Iterable[dict[str, Any]] = (),
        succeeded_inputs: Iterable[str] = (),
        columns: list[str] | None = None,
    ) -> Merged:
        """The catalog with the journal applied, then `succeeded_inputs` (their failures forgotten), then
        `rows` (upserted) and `failed` (recorded). Returns (episodes table, failure rows, episodes_changed,
        failures_changed, pending relpaths). Every step is "set or delete by key" (episode id; a failure's
        input path), so applying the journal again over its own result changes nothing.

        The episodes stay an Arrow table (sorted by id): only the few journal and upserted rows become
        Python objects, so a catalog of 100,000 episodes is merged without building 100,000 dicts."""
        catalog = self._read_catalog(EPISODES_REL, schemas.EPISODE, columns)
        failures: dict[str, list[dict[str, Any]]] = {}  # by input path
        for f in self._read_catalog(FAILURES_REL, schemas.FAILURE).to_pylist():
            failures.setdefault(f["input_path"], []).append(f)
        failures_changed = False

        def forget(input_path: str) -> None:
            nonlocal failures_changed
            failures_changed |= failures.pop(input_path, None) is not None

        def fail(row: dict[str, Any]) -> None:
            nonlocal failures_changed
            failures[row["input_path"]] = [row]
            failures_changed = True

        upserts: dict[str, dict[str, Any]] = {}
        pending = self._pending()
        for _, kind, row, input_path in pending:
            if kind == "episode":
                upserts[row["episode_id"]] = row
                forget(input_path)
            else:
                fail(row)
        for input_path in succeeded_inputs:
            forget(input_path)
        for row in rows:
            upserts[row["episode_id"]] = row
        for row in failed:
            fail(row)
        episodes = _upserted(catalog, upserts, columns) if upserts else catalog
        flat = sorted(
            (f for group in failures.values() for f in group),
            key=lambda f: (f["episode_id"] or "", f["input_path"] or ""),
        )
        return episodes, flat, bool(upserts), failures_changed, [rel for rel, *_ in pending]

    def episodes(self, columns: list[str] | None = None) -> pa.Table:
        """Every catalogued episode, sorted by id (journal entries of a running or killed ingest included);
        `columns`: only those (with episode_id), read from the file and nothing else."""
        if columns is None:
            table, *_ = self._merged()
            return table
        return self._merged_columns(list(dict.fromkeys(["episode_id", *columns])))

    def failures(self) -> pa.Table:
        _, rows, *_ = self._merged()
        return pa.Table.from_pylist(rows, schema=schemas.FAILURE)

    def known_hashes(self) -> dict[str, str]:
        table = self.episodes(columns=["content_hash"])  # two columns: cheap on a catalog of any size
        return dict(zip(table.column("episode_id").to_pylist(), table.column("content_hash").to_pylist()))

    def compact(
        self,
        *,
        rows: Iterable[dict[str, Any]] = (),
        failed: Iterable[dict[str, Any]] = (),
        succeeded_inputs: Iterable[str] = (),
    ) -> None:
        """Merge the journal (and the given changes) into episodes.parquet / failures.parquet, then delete
        the journal entries merged. Tables are written before entries are deleted; a crash in between
        only means the same entries are applied again, which changes nothing."""
        with self._catalog_lock(exclusive=True):
            episodes, failures, episodes_changed, failures_changed, pending = self._merge(
                rows=rows, failed=failed, succeeded_inputs=succeeded_inputs
            )
            if episodes_changed:
                # row groups of a few thousand rows: the writer never holds a whole large catalog encoded
                self.storage.write_table(episodes, EPISODES_REL, row_group_size=CATALOG_ROW_GROUP)
            if failures_changed:
                self.storage.write_table(pa.Table.from_pylist(failures, schema=schemas.FAILURE), FAILURES_REL)
            for rel in pending:
                self.storage.remove(rel)

    def upsert_episodes(self, rows: Iterable[dict[str, Any]]) -> None:
        """Add or replace catalog rows by episode id (kept sorted by id)."""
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


class CatalogJournal:
    """The driver's record of one ingest run: one small atomic file per finished episode or failure,
    written the moment its result arrives (after the worker wrote the episode's frame table and media),
    compacted into the catalog tables by `compact()`."""

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        # Names sort by run start, then order of arrival: the journal replays in the order it was written.
        self.run = f"{time.time_ns():020d}-{uuid.uuid4().hex[:8]}"
        self.seq = 0
        self.succeeded_inputs: list[str] = []
        self.written = 0  # entries since the last compaction

    def _write(self, kind: str, table: pa.Table) -> None:
        rel = f"{PENDING_REL}/{self.run}-{self.seq:09d}.{kind}.parquet"
        self.seq += 1
        self.workspace.storage.write_table(table, rel)
        self.written += 1

    def episode(self, row: dict[str, Any], input_path: str) -> None:
        """An ingested episode (its files are complete): its catalog row; forgets failures of `input_path`."""
        table = pa.Table.from_pylist([row], schema=schemas.EPISODE)
        self._write("episode", table.replace_schema_metadata({_INPUT_KEY: input_path.encode()}))

    def failure(self, row: dict[str, Any]) -> None:
        self._write("failure", pa.Table.from_pylist([row], schema=schemas.FAILURE))

    def skipped(self, input_path: str) -> None:
        """An unchanged input: its old failure rows are forgotten at the next compaction. Kept in memory
        only: a rerun finds the input unchanged again and does the same."""
        self.succeeded_inputs.append(input_path)

    def compact(self, *, always: bool = False) -> None:
        """Merge the journal into the catalog tables (`always`: even when this run wrote nothing, so
        entries left by a killed run are merged too)."""
        if always or self.written or self.succeeded_inputs:
            self.workspace.compact(succeeded_inputs=self.succeeded_inputs)
        self.succeeded_inputs = []
        self.written = 0
