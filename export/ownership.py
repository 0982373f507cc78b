"""Which export folders are ours, and one export writing each at a time.

An export's name folder (`<out>/<name>/`) holds what export writes, replaces and deletes: `mixture.json`,
`failures.parquet`, `.pieces/`, the shard folders and `openpi/` (`openpi/<shard>/norm_stats.json`,
export/openpi.py; a stale shard's folder there is removed only while it holds nothing else).
It writes into the folder only when it is ours:

- it holds our marker, `.activescale_export.json` (written when export first takes the folder); or
- it holds none of those names, so nothing of anyone's can be clobbered (the marker is written now;
  other files of the user's stay where they are, never touched); or
- it is an export of an activescale version from before the marker, recognised when each of those
  names it holds is exactly what export writes: `mixture.json` with our format and exporter keys and
  every shard it lists carrying our shard record; `failures.parquet` with our failure columns and
  stage "export" only; `.pieces/` holding only `<shard>-<16 hex digits>` folders; `openpi/` holding only
  `<shard>/norm_stats.json` of shards with our record. The marker is added.

Anything else is refused before anything is written (`ExportError`, exit 2), naming the file. A shard
folder is replaced only when it holds `SHARD_RECORD` (checked where shards are planned).

`export_lock` keeps a second export from writing the same name folder at the same time: a lock file
held with `flock` for the whole export (local folders; object stores have no such lock).
"""

import fcntl
import json
import os
import re
from contextlib import suppress
from pathlib import Path
from typing import Any

import schemas
from core import __version__
from core.storage import Storage, StorageError
from export.errors import ExportError
from export.openpi import NORM_STATS, OPENPI_DIR
from schemas.manifest import ManifestError, parse_manifest
from schemas.names import MIXTURE_FILE, SHARD_RECORD

MARKER = ".activescale_export.json"  # in the name folder: this folder is an activescale export
LOCK = ".activescale_export.lock"  # in the name folder: held by the export writing it
MANIFEST = MIXTURE_FILE
FAILURES = "failures.parquet"  # beside mixture.json while some episode cannot be exported (schemas.FAILURE)
PIECES = ".pieces"  # under the name folder; one subfolder per shard being written
EXPORT_FORMAT = "activescale-export/1"
_PIECES_FOLDER = re.compile(r".+-[0-9a-f]{16}")


def _refuse(store: Storage, rel: str, why: str) -> ExportError:
    return ExportError(
        f"{store.join(rel)}: {why}; {store.join()} is not an activescale export folder (no {MARKER}), so "
        "export leaves it as it is: move it away, or export with another --out or --name"
    )


def _legacy_manifest(store: Storage) -> str | None:
    """Why mixture.json is not one an older activescale export wrote, or None when it is."""
    try:
        manifest = parse_manifest(store.read_text(MANIFEST), MANIFEST)
    except (StorageError, ManifestError, UnicodeDecodeError) as exc:
        return f"not a mixture manifest export wrote ({exc})"
    if not str(manifest.get("exporter", "")).startswith("activescale "):
        return "not a mixture manifest export wrote (no activescale exporter key)"
    for entry in manifest["shards"]:
        path = entry["path"]
        if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9._-]*", path):
            return f"lists a shard path {path!r} that export does not write"
        if not store.exists(f"{path}/{SHARD_RECORD}"):
            return f"lists the shard {path!r}, which has no {SHARD_RECORD}"
    return None


def _legacy_failures(store: Storage) -> str | None:
    try:
        table = store.read_table(FAILURES)
    except StorageError as exc:
        return f"not a failure table export wrote ({exc})"
    if table.schema.names != schemas.FAILURE.names or set(table.column("stage").to_pylist()) - {"export"}:
        return "not a failure table export wrote (other columns, or a stage other than export)"
    return None


def _legacy_pieces(store: Storage) -> str | None:
    for name in store.listdir(PIECES):
        if not (_PIECES_FOLDER.fullmatch(name) and store.isdir(f"{PIECES}/{name}")):
            return f"holds {PIECES}/{name}, which export does not write"
    return None


def _legacy_openpi(store: Storage) -> str | None:
    if not store.isdir(OPENPI_DIR):
        return "not a folder of openpi statistics export writes"
    for name in store.listdir(OPENPI_DIR):
        folder = f"{OPENPI_DIR}/{name}"
        if not (store.exists(f"{name}/{SHARD_RECORD}") and store.listdir(folder) == [NORM_STATS]):
            return f"holds {folder}, which is not only the norm_stats.json export writes for its shard {name}"
    return None


def check_folder(store: Storage) -> None:
    """Refuse (ExportError naming the file) a name folder that is not ours; nothing is written."""
    if not store.exists("") or store.exists(MARKER):
        return
    checks = ((MANIFEST, _legacy_manifest), (FAILURES, _legacy_failures), (PIECES, _legacy_pieces))
    for rel, check in (*checks, (OPENPI_DIR, _legacy_openpi)):
        if store.exists(rel) and (why := check(store)) is not None:
            raise _refuse(store, rel, why)


def claim_folder(store: Storage) -> None:
    """`check_folder`, then mark the folder ours (MARKER). Call with the export lock held."""
    check_folder(store)
    if not store.exists(MARKER):
        write_marker(store)


def write_marker(store: Storage, manifest_sha256: str | None = None) -> None:
    """The name folder's marker; `manifest_sha256`: the digest of the mixture.json just written, which
    `--check` compares (an edited manifest is reported even where nothing else can be recomputed)."""
    record = {"format": EXPORT_FORMAT, "exporter": f"activescale {__version__}"}
    if manifest_sha256 is not None:
        record["manifest_sha256"] = manifest_sha256
    store.write_text(json.dumps(record, indent=1), MARKER)


def read_marker(root: Path) -> dict[str, Any] | None:
    try:
        record = json.loads((Path(root) / MARKER).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return record if isinstance(record, dict) else None


class ExportLock:
    """`flock` on the name folder's LOCK file for one export (a no-op on other filesystems). A second
    export of the same folder is refused at once, saying another export is writing there."""

    def __init__(self, store: Storage) -> None:
        self.store, self._file = store, None

    def acquire(self) -> "ExportLock":
        if not self.store.is_local:
            return self
        path = self.store.local_root / LOCK
        for _ in range(5):  # the holder may unlink the file as it finishes: lock the file that is there
            try:
                handle = open(path, "a+")
            except OSError as exc:
                raise ExportError(f"{path}: cannot create the export's lock file: {exc.strerror or exc}") from exc
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.seek(0)
                holder = handle.read().strip() or "unknown"
                handle.close()
                raise ExportError(
                    f"{self.store.join()}: another export is writing there (process {holder}); wait for it to "
                    "finish, or export with another --out or --name"
                ) from None
            try:
                same = os.stat(path).st_ino == os.fstat(handle.fileno()).st_ino
            except FileNotFoundError:
                same = False
            if same:
                handle.seek(0)
                handle.truncate()
                handle.write(f"{os.getpid()}\n")
                handle.flush()
                self._file = handle
                return self
            handle.close()
        raise ExportError(f"{path}: cannot take the export lock (the file keeps being replaced)")

    def release(self) -> None:
        if self._file is None:
            return
        with suppress(OSError):
            os.unlink(self.store.local_root / LOCK)  # while still held: a waiting export locks a new file
        self._file.close()
        self._file = None


def open_export_folder(out: str | Path, name: str) -> tuple[Storage, ExportLock]:
    """The name folder `out/name` as Storage, ours (`claim_folder`) and locked for this export."""
    try:
        store = Storage.at(f"{str(out).rstrip('/')}/{name}")
        check_folder(store)  # before anything is created in a folder that is not ours
        store.makedirs()
    except StorageError as exc:
        raise ExportError(f"export folder: {exc}") from exc
    lock = ExportLock(store).acquire()
    try:
        claim_folder(store)
    except BaseException:
        lock.release()
        raise
    return store, lock
