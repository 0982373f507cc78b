"""The workspace catalog: two Delta Lake tables, `catalog/episodes` and `catalog/failures` (delta-rs).

Any Delta reader opens them (`polars.scan_delta`, DuckDB's `delta_scan`, Spark); each holds the
Arrow schema of schemas.EPISODE / schemas.FAILURE, one row per episode id / per failed input (per
failed episode of it, where one input holds several: a LeRobot v3.0 data file).

- **Writes are commits.** New episodes are appended (a blind append: concurrent ingests never conflict);
  an episode id that is already there is replaced by an overwrite whose predicate names it (Delta's
  "replaceWhere"), which reads only the key column and rewrites only the files holding it.
  Which ids are there is looked up, by id, unless a lookup of this process (an ingest's planning) found
  them absent at the version the commit is made on.
  The failures of an input replace its earlier ones; an input that now succeeds or is unchanged forgets
  them. Two writers that do touch the same files are told so by Delta's commit protocol
  (`CommitFailedError`) and the losing commit is retried on the new version (`COMMIT_TRIES`).
- **Nothing rewrites a table but `optimize`** (`activescale catalog optimize`: Delta's compaction of
  small files, sorted by key so a replace of a few ids reads few files, then a vacuum that keeps
  every file a reader of the last `VACUUM_RETENTION_HOURS` may still open).
- **Reads** project columns and push filters down into the Parquet files (`episodes(columns=…)` reads
  only those columns), and any past version can be read (`version=`: time travel, what
  `export lerobot --catalog-version N` uses).
- **Where the tables live.** A local workspace holds them in its folder; one on an object store that
  delta-rs opens itself (`s3://`, `gs://`, `az://`, `abfss://`) holds them there, with delta-rs's
  storage options from the environment (on S3, concurrent writers need S3's conditional writes or a
  locking provider: Delta's rule, see delta-rs's S3 docs). A filesystem only fsspec knows (`memory://`,
  which lives in one process) keeps its catalog in a folder of this process's temporary space.
- **New fields.** A table written before a field of the schema existed gains it, null in its old
  rows, by one metadata-only commit before the first write that holds it (Delta's schema merge);
  reads cast what a table holds to the schema, a missing field as null.
- **Migration.** A workspace of an older activescale (`catalog/episodes.parquet`, `failures.parquet`
  and the `pending/` journal) is converted once, on first use, with a warning; the old files move to
  `catalog/parquet-before-delta/`.
"""

import logging
import re
import time
from collections.abc import Callable, Iterable
from typing import Any, Final

import pyarrow as pa
import pyarrow.compute as pc

import schemas
from core.errors import ActivescaleError
from core.interrupts import defers_ctrl_c
from core.storage import Storage
from core.tempdirs import process_folder

EPISODES_TABLE: Final = "catalog/episodes"
FAILURES_TABLE: Final = "catalog/failures"
LEGACY_FOLDER: Final = "catalog/parquet-before-delta"
COMMIT_TRIES: Final = 8
# Keys a lookup filters in the scan (an IN list); more are matched against every row as it streams by:
# DataFusion plans a long IN list slowly (100,000 keys over 1M rows: 20 s, against 1 s for a stream)
IN_LIST_MAX: Final = 2000
VACUUM_RETENTION_HOURS: Final = 168  # a week: no running reader still needs a file removed after that
DELTA_SCHEMES: Final = ("s3", "s3a", "gs", "gcs", "az", "abfs", "abfss", "azure")
log = logging.getLogger(__name__)


class CatalogError(ActivescaleError, RuntimeError):
    """A catalog table that cannot be read or written (named, with delta-rs's reason)."""


def _table_uri(storage: Storage, rel: str) -> str:
    if storage.is_local:
        return str(storage.local_root / rel)
    scheme = storage.uri.split("://", 1)[0].lower()
    if scheme in DELTA_SCHEMES:
        return storage.join(rel)
    # memory:// and the like: the catalog is as process-local as the workspace, and dies with the process
    return str(process_folder(f"catalog:{storage.uri}", "activescale-catalog-") / rel)


def _delta_schema(schema: pa.Schema) -> pa.Schema:
    """Delta has microsecond timestamps only: the `[s]` ones are written as `[us]` (read back as `[s]`)."""
    fields = [f.with_type(pa.timestamp("us", tz=f.type.tz)) if pa.types.is_timestamp(f.type) else f for f in schema]
    return pa.schema(fields)


def _with_new_fields(existing: pa.DataType, ours: pa.DataType) -> pa.DataType:
    """`existing` (a table's type) with the fields of `ours` it lacks added, in structs and in the
    values of lists, at any depth; the types it has are kept as they are."""
    if pa.types.is_struct(existing) and pa.types.is_struct(ours):
        have = [existing.field(i) for i in range(existing.num_fields)]
        names = {f.name for f in have}
        kept = [
            f.with_type(_with_new_fields(f.type, ours.field(f.name).type)) if ours.get_field_index(f.name) >= 0 else f
            for f in have
        ]
        return pa.struct(kept + [ours.field(i) for i in range(ours.num_fields) if ours.field(i).name not in names])
    lists = (pa.types.is_list, pa.types.is_large_list)
    if any(is_list(existing) for is_list in lists) and any(is_list(ours) for is_list in lists):
        make = pa.list_ if pa.types.is_list(existing) else pa.large_list
        return make(existing.value_field.with_type(_with_new_fields(existing.value_type, ours.value_type)))
    return existing


_SAFE_KEY = re.compile(r"^[A-Za-z0-9._/-]+$")  # episode ids (core.workspace.split_episode_id's rule)


def _in_list(key: str, values: list[str]) -> str | None:
    """`key IN ('a', 'b')`, or None where a value is not a plain key (episode ids are: see _SAFE_KEY)
    and would need quoting."""
    if not values or not all(isinstance(v, str) and _SAFE_KEY.match(v) for v in values):
        return None
    return f"{key} IN ({', '.join(repr(v) for v in values)})"


def _chunks(values: list[str]) -> list[list[str]]:
    return [values[i : i + IN_LIST_MAX] for i in range(0, len(values), IN_LIST_MAX)]


class _Absent:
    """Keys a lookup found absent from a table at one version: rows of them need no look before they
    are appended. Delta's versions are consecutive, so a commit of this process at the next version
    means no other writer committed between: the keys stay known absent (but those it wrote). Any
    other version, and what was known is forgotten (the keys are looked for again)."""

    def __init__(self) -> None:
        self.version: int | None = None
        self.keys: set[str] = set()

    def at(self, version: int) -> set[str]:
        return self.keys if version == self.version else set()

    def learn(self, version: int, keys: set[str]) -> None:
        if version != self.version:
            self.version, self.keys = version, set()
        self.keys |= keys

    def committed(self, before: int, after: int, keys: set[str]) -> None:
        """This process wrote rows of `keys` on version `before`; its commit is version `after`."""
        if before == self.version and after == before + 1:
            self.version, self.keys = after, self.keys - keys
        else:
            self.version, self.keys = None, set()


class CatalogTable:
    """One Delta table of the catalog with its Arrow schema; `key` is its row identity."""

    def __init__(self, storage: Storage, rel: str, schema: pa.Schema, key: str) -> None:
        self.rel, self.schema, self.key = rel, schema, key
        self.uri = _table_uri(storage, rel)
        self.where = storage.join(rel)
        self._absent = _Absent()
        self._has_fields = False  # the table holds every field of `schema` (checked once per process)

    @defers_ctrl_c  # delta-rs can swallow a Ctrl-C raised in its Python callbacks
    def _open(self, version: int | None = None) -> Any:
        from deltalake import DeltaTable
        from deltalake.exceptions import TableNotFoundError

        try:
            return DeltaTable(self.uri, version=version)
        except TableNotFoundError:
            if version is not None:
                raise CatalogError(f"{self.where}: has no version {version} (no table yet)") from None
            return None
        except Exception as exc:  # delta-rs raises its own errors and plain ones for a bad version
            if version is not None:
                latest = self.version()
                if latest is not None and not 0 <= version <= latest:  # delta-rs's own words name another number
                    raise CatalogError(
                        f"{self.where}: has no version {version} (its versions are 0 to {latest})"
                    ) from exc
                raise CatalogError(
                    f"{self.where}: cannot read version {version} (its versions are 0 to {latest}; `catalog optimize` "
                    f"vacuums files only older versions read): {exc}"
                ) from exc
            raise CatalogError(f"{self.where}: unreadable Delta table: {exc}") from exc

    @defers_ctrl_c
    def exists(self) -> bool:
        from deltalake import DeltaTable

        return bool(DeltaTable.is_deltatable(self.uri))

    def version(self) -> int | None:
        """The table's current version (None: no table yet)."""
        table = self._open()
        return None if table is None else int(table.version())

    @defers_ctrl_c
    def read(
        self, columns: list[str] | None = None, version: int | None = None, keys: Iterable[str] | None = None
    ) -> pa.Table:
        """Rows (`columns` only; `keys`: only the rows of those keys, the filter pushed into the scan) at
        `version` (None: the latest), in the catalog's Arrow types.

        A filtered read goes through delta-rs's DataFusion engine (files its merges write hold
        `string_view` columns, whose statistics pyarrow's own dataset filter cannot compare); more than
        `IN_LIST_MAX` keys are matched as the rows stream by (`_find`)."""
        table = self._open(version)
        return self._scan(table, columns, None) if keys is None else self._find(table, columns, sorted(set(keys)))

    @defers_ctrl_c
    def lookup(self, keys: Iterable[str], columns: list[str] | None = None) -> pa.Table:
        """`read(columns, keys=keys)` of the latest version; the keys it did not find are remembered with
        that version, so `upsert` appends their rows without looking for them again (while no other
        writer has committed since: see `_Absent`)."""
        wanted = sorted(set(keys))
        table = self._open()
        data = self._find(table, columns, wanted)
        if table is not None:
            self._absent.learn(int(table.version()), set(wanted) - set(data.column(self.key).to_pylist()))
        return data

    @defers_ctrl_c
    def read_prefix(self, prefix: str, columns: list[str] | None = None) -> pa.Table:
        """The latest rows whose key starts with `prefix` (a key range, pushed into the scan: files whose
        statistics lie outside it are not opened)."""
        if not prefix:
            return self.read(columns)
        upper = prefix[:-1] + chr(ord(prefix[-1]) + 1)  # the first key after every key with the prefix
        return self._scan(self._open(), columns, [(self.key, ">=", prefix), (self.key, "<", upper)])

    def _schema(self, columns: list[str] | None) -> pa.Schema:
        return self.schema if columns is None else pa.schema([self.schema.field(c) for c in columns])

    def _scan(self, table: Any, columns: list[str] | None, filters: list[tuple[str, str, Any]] | None) -> pa.Table:
        """`columns` of the rows of `table` (a snapshot; None: no table) that `filters` keep (conditions
        all rows meet; None: every row). An `in` of no values keeps none: nothing is read."""
        schema = self._schema(columns)
        if table is None or any(op == "in" and not values for _, op, values in filters or ()):
            return schema.empty_table()
        try:
            if filters is None:
                data = table.to_pyarrow_dataset().to_table(columns=schema.names)
            else:
                data = table.to_pyarrow_table(columns=schema.names, filters=filters, engine="datafusion")
        except (OSError, pa.ArrowException, ValueError) as exc:
            raise CatalogError(f"{self.where}: unreadable Delta table: {exc}") from exc
        return data.select(schema.names).cast(schema)

    def _find(self, table: Any, columns: list[str] | None, keys: list[str]) -> pa.Table:
        """`columns` of the rows of `keys` in `table` (a snapshot; None: no table), in no order."""
        if len(keys) <= IN_LIST_MAX:
            return self._scan(table, columns, [(self.key, "in", keys)])
        schema = self._schema(columns)
        if table is None:
            return schema.empty_table()
        values = pa.array(keys, pa.string())
        try:
            reader = table.to_pyarrow_dataset().scanner(columns=schema.names).to_reader()
            kept = [b.filter(pc.is_in(b.column(self.key).cast(pa.string()), value_set=values)) for b in reader]
            data = pa.Table.from_batches(kept, schema=reader.schema)
        except (OSError, pa.ArrowException, ValueError) as exc:
            raise CatalogError(f"{self.where}: unreadable Delta table: {exc}") from exc
        return data.select(schema.names).cast(schema)

    @defers_ctrl_c
    def _commit(self, what: str, write: Any) -> None:
        """Run `write` (one commit), again on a newer version while Delta reports a conflicting commit."""
        from deltalake.exceptions import CommitFailedError, DeltaError

        for attempt in range(COMMIT_TRIES):
            try:
                write()
                return
            except (CommitFailedError, DeltaError) as exc:
                conflict = isinstance(exc, CommitFailedError) or "already exists" in str(exc).lower()
                if not conflict or attempt == COMMIT_TRIES - 1:
                    raise CatalogError(f"{self.where}: cannot {what}: {exc}") from exc
                time.sleep(0.05 * (attempt + 1))

    def _add_new_fields(self, table: Any) -> None:
        """Give `table` (a snapshot: delta-rs moves it to the version it commits) the fields of the
        schema it lacks (a table written by an older activescale), before rows holding them go in."""
        if self._has_fields:
            return
        from deltalake import write_deltalake

        current = pa.schema(table.schema().to_arrow())
        wanted = _with_new_fields(pa.struct(list(current)), pa.struct(list(_delta_schema(self.schema))))
        if not wanted.equals(pa.struct(list(current))):
            added = pa.schema(list(wanted)).empty_table()
            self._commit_on(
                table, "add new fields", lambda t: write_deltalake(t, added, mode="append", schema_mode="merge")
            )
            log.info("%s: the table gained the fields of this version's schema (null in its rows)", self.where)
        self._has_fields = True

    def append(self, rows: pa.Table) -> None:
        from deltalake import write_deltalake

        table = None if self._has_fields else self._open()
        if table is not None:
            self._add_new_fields(table)
        data = rows.cast(_delta_schema(self.schema))
        self._commit("append rows", lambda: write_deltalake(self.uri, data, mode="append"))

    def ensure(self) -> None:
        """Create the table, empty, where there is none (a reader of the workspace then finds both)."""
        if not self.exists():
            self.append(self.schema.empty_table())

    def upsert(self, rows: pa.Table) -> None:
        """Rows replacing those of the same key, the others appended. Only keys not known absent (see
        `lookup`) are looked for; where none is there, the rows are a blind append."""
        if not rows.num_rows:
            return
        table = self._open()
        if table is None:  # the first rows: nothing to replace
            self.append(rows)
            return
        self._add_new_fields(table)
        version, keys = int(table.version()), set(rows.column(self.key).to_pylist())
        unknown = sorted(keys - self._absent.at(version))
        held = self._find(table, [self.key], unknown).column(0).to_pylist() if unknown else []
        data = rows.cast(_delta_schema(self.schema))
        if not held:  # the common case (new episodes)
            from deltalake import write_deltalake

            self._commit_on(table, "append rows", lambda target: write_deltalake(target, data, mode="append"))
        else:
            self._replace(table, data, sorted(keys))
        self._absent.committed(version, int(table.version()), keys)

    def _replace(self, table: Any, data: pa.Table, keys: list[str]) -> None:
        """The rows of `keys` replaced by `data` (those keys' rows): a Delta overwrite whose predicate
        names the keys ("replaceWhere"). delta-rs finds the files holding them by reading only the key
        column and rewrites just those; a merge reads every column of every file whose key range
        overlaps them, which in a catalog of unsorted appends is all of them (31 s and 11 GiB at a
        million episodes against 0.1 s). One commit per `IN_LIST_MAX` keys; a merge for keys that
        would need quoting."""
        from deltalake import write_deltalake

        chunks = _chunks(keys)
        if any(_in_list(self.key, c) is None for c in chunks):
            predicate = f"t.{self.key} = s.{self.key}"

            def merge(target: Any) -> None:
                target.merge(
                    data, predicate, source_alias="s", target_alias="t"
                ).when_matched_update_all().when_not_matched_insert_all().execute()

            self._commit_on(table, "replace rows", merge)
            return
        for i, chunk in enumerate(chunks):
            part = data.filter(pc.is_in(data.column(self.key), value_set=pa.array(chunk, pa.string())))
            where = _in_list(self.key, chunk)

            def overwrite(target: Any, part: pa.Table = part, where: str | None = where) -> None:
                write_deltalake(target, part, mode="overwrite", predicate=where)

            self._commit_on(table if i == 0 else None, "replace rows", overwrite)

    def _commit_on(self, table: Any, what: str, write: Callable[[Any], None]) -> None:
        """`_commit` of `write(target)`: on `table` (the snapshot looked in: delta-rs then moves it to the
        version it commits; None: the latest) first, on the latest version when retried."""
        snapshot = [] if table is None else [table]
        self._commit(what, lambda: write(snapshot.pop() if snapshot else self._open()))

    def delete_keys(self, keys: Iterable[str]) -> None:
        """Drop the rows whose key is one of `keys` (only those present cost a commit)."""
        wanted = sorted(set(keys))
        if not wanted or not self.exists():
            return
        present = self.read([self.key], keys=wanted)
        if not present.num_rows:
            return
        present_keys = sorted(set(present.column(self.key).to_pylist()))
        if all(_in_list(self.key, c) is not None for c in _chunks(present_keys)):
            for chunk in _chunks(present_keys):  # reads the key column only (see _replace)
                where = _in_list(self.key, chunk)
                self._commit("delete rows", lambda where=where: self._open().delete(where))
            return
        source = pa.table({self.key: pa.array(present_keys, pa.string())})

        def delete() -> None:
            table = self._open()
            table.merge(
                source, f"t.{self.key} = s.{self.key}", source_alias="s", target_alias="t"
            ).when_matched_delete().execute()

        self._commit("delete rows", delete)

    @defers_ctrl_c
    def optimize(self, retention_hours: int = VACUUM_RETENTION_HOURS) -> dict[str, Any]:
        """Delta's compaction of small files, then a vacuum of files unused for `retention_hours`."""
        table = self._open()
        if table is None:
            return {"table": self.where, "version": None}
        # sorted by key (a z-order on one column): files then hold disjoint key ranges, so a later
        # replace of a few ids opens the files holding them, not every file
        metrics = table.optimize.z_order([self.key])
        removed = table.vacuum(retention_hours=retention_hours, dry_run=False, enforce_retention_duration=False)
        table.create_checkpoint()
        return {
            "table": self.where,
            "version": int(table.version()),
            "files_added": int(metrics.get("numFilesAdded", 0)),
            "files_removed": int(metrics.get("numFilesRemoved", 0)),
            "files_vacuumed": len(removed),
        }


class Catalog:
    """The two tables of a workspace's catalog."""

    def __init__(self, storage: Storage) -> None:
        self.storage = storage
        self.episodes = CatalogTable(storage, EPISODES_TABLE, schemas.EPISODE, "episode_id")
        self.failures = CatalogTable(storage, FAILURES_TABLE, schemas.FAILURE, "input_path")
        self._migrated = False

    def migrate(self) -> None:
        """Convert an older workspace's parquet catalog (and its journal) to the Delta tables, once."""
        if self._migrated:
            return
        self._migrated = True
        from core.legacy_catalog import legacy_catalog, retire_legacy_catalog

        found = legacy_catalog(self.storage)
        if found is None or self.episodes.exists():
            return
        episodes, failures = found
        self.episodes.append(episodes)
        if failures.num_rows:
            self.failures.append(failures)
        retire_legacy_catalog(self.storage, LEGACY_FOLDER)
        log.warning(
            "workspace %s: catalog migrated to Delta Lake tables %s and %s (%d episodes, %d failures); "
            "the old parquet files are in %s",
            self.storage.uri,
            EPISODES_TABLE,
            FAILURES_TABLE,
            episodes.num_rows,
            failures.num_rows,
            LEGACY_FOLDER,
        )
