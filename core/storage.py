"""Where workspace (and export) files live: a local folder or any fsspec filesystem, behind one facade.

`Storage.at(x)` takes a local path, a `file://` URI or any fsspec URI (`memory://…`, `s3://bucket/…`,
`gs://…`, chained ones such as `simplecache::s3://…`) and gives an object that reads and writes
files by *relative* path (`"catalog/episodes.parquet"`), so no code above it assumes a local disk.

Guarantees:
- `write_table`, `write_text`, `write_bytes` and `put_file` never leave a half-written file under the
  final name. Locally: a hidden temporary name in the same folder, then `os.replace` (atomic). On
  other filesystems: a hidden temporary key in the same folder, then a move; on object stores (S3,
  GCS) a key becomes visible only once its upload is complete, so readers see the old bytes or the new.
- `staged_dir(rel)` yields a local folder; when the block succeeds it replaces the folder `rel` whole.
  Locally that is a sibling folder and two renames (the old one is moved aside first). Elsewhere the
  files are uploaded to a hidden temporary prefix first, then the old folder is deleted and the new
  files are moved in one by one: each file appears whole, but the *folder* is not replaced
  atomically — for a moment it can be missing or hold only some files. Callers therefore write the
  catalog row that points at a folder only after `staged_dir` has returned.
- On an error nothing of the new folder or file is left (temporaries are removed, best effort).
- Names starting with "." are temporaries: `glob` and `listdir` leave them out.

`memory://` is fsspec's in-process filesystem: it exists in one Python process only, so a
`memory://` workspace works with `--workers 1` (no worker processes, no Ray) and vanishes at exit;
it is for tests. `s3://`, `gs://`, … need their fsspec package (s3fs, gcsfs, …) installed.
"""

from __future__ import annotations

import fcntl
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path, PurePosixPath
from typing import IO, TYPE_CHECKING, Any, TypeVar

import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pyarrow.fs as pafs
    from fsspec import AbstractFileSystem

from core.errors import ActivescaleError

_T = TypeVar("_T")
_URI = re.compile(r"^[A-Za-z][A-Za-z0-9+.-]*://")
LOCAL_PROTOCOLS = ("file", "local")
PROCESS_LOCAL_PROTOCOLS = ("memory",)  # filesystems that exist in one process only


class StorageError(ActivescaleError, OSError):
    """A storage location that cannot be opened, read or written; names the location and the problem."""


class StorageFileNotFoundError(StorageError, FileNotFoundError):
    """A file or folder that does not exist."""


def is_uri(where: str | os.PathLike[str]) -> bool:
    """True for `scheme://…` and chained fsspec URLs (`a::b://…`); False for plain paths."""
    return isinstance(where, str) and (bool(_URI.match(where)) or "::" in where)


def _tmp_name(name: str) -> str:
    return f".{name}.{uuid.uuid4().hex}.tmp"


def _missing_package(protocol: str) -> str | None:
    try:
        from fsspec.registry import known_implementations
    except ImportError:  # pragma: no cover - fsspec always has it
        return None
    entry = known_implementations.get(protocol)
    if not entry:
        return None
    return str(entry["class"]).split(".", 1)[0]


class Storage:
    """Files under one root, addressed by relative POSIX paths. Build one with `Storage.at`."""

    def __init__(self, uri: str, fs: AbstractFileSystem, root: str, local_root: Path | None = None) -> None:
        self.uri = uri  # what the user gave, for messages
        self.fs = fs  # an fsspec filesystem (LocalFileSystem for local roots)
        self.root = root  # the root as a path of `fs` (no protocol)
        self._local_root = local_root
        self._arrow_fs: pafs.FileSystem | None = None

    # -- construction ------------------------------------------------------------------------------

    @classmethod
    def at(cls, where: str | os.PathLike[str] | Storage) -> Storage:
        """A local path, `file://` URI or any fsspec URI → Storage; raises `StorageError`."""
        if isinstance(where, Storage):
            return where
        if not is_uri(where):
            return cls._for_local(str(where), Path(where))
        text = str(where)
        protocol = text.split("://", 1)[0].split("::")[-1] if "://" in text else text.split("::")[0]
        if protocol in LOCAL_PROTOCOLS and "::" not in text:
            from fsspec.implementations.local import LocalFileSystem

            return cls._for_local(text, Path(LocalFileSystem._strip_protocol(text)))
        try:
            from fsspec.core import url_to_fs

            fs, root = url_to_fs(text)
        except ImportError as exc:
            package = _missing_package(protocol)
            need = f"the package {package} (`pip install {package}`)" if package else "a package that is not installed"
            raise StorageError(f"{text}: the {protocol}:// filesystem needs {need}: {exc}") from exc
        except ValueError as exc:
            if "protocol" in str(exc).lower():
                raise StorageError(
                    f"{text}: unknown filesystem protocol {protocol!r} (no fsspec implementation; give a local "
                    f"path, file://, memory://, s3:// (package s3fs), gs:// (gcsfs), …): {exc}"
                ) from exc
            raise StorageError(f"{text}: cannot open this location: {exc}") from exc
        except Exception as exc:  # credentials, bad options: whatever the implementation raises
            raise StorageError(f"{text}: cannot open this location: {type(exc).__name__}: {exc}") from exc
        root = root.rstrip("/") or root
        return cls(text, fs, root)

    @classmethod
    def _for_local(cls, uri: str, path: Path) -> Storage:
        from fsspec.implementations.local import LocalFileSystem

        return cls(uri, LocalFileSystem(), str(path), path)

    # -- what it is --------------------------------------------------------------------------------

    @property
    def is_local(self) -> bool:
        return self._local_root is not None

    @property
    def location(self) -> str:
        """What re-opens this storage in another process (`Storage.at(location)`): the absolute folder
        when local (a worker's working folder may differ), else the URI."""
        return str(self.local_root.absolute()) if self.is_local else self.uri

    @property
    def process_local(self) -> bool:
        """A filesystem that exists in this process only (memory://): no worker process can see it."""
        protocol = self.fs.protocol
        protocols = (protocol,) if isinstance(protocol, str) else tuple(protocol)
        return any(p in PROCESS_LOCAL_PROTOCOLS for p in protocols)

    @property
    def local_root(self) -> Path:
        if self._local_root is None:
            raise StorageError(f"{self.uri} is not a local folder (it is a {self.fs.protocol} filesystem)")
        return self._local_root

    @property
    def arrow_fs(self) -> pafs.FileSystem:
        """A pyarrow filesystem for `arrow_path(rel)` (native for local roots, fsspec-backed otherwise)."""
        if self._arrow_fs is None:
            import pyarrow.fs as pafs

            self._arrow_fs = pafs.LocalFileSystem() if self.is_local else pafs.PyFileSystem(pafs.FSSpecHandler(self.fs))
        return self._arrow_fs

    def arrow_path(self, rel: str) -> str:
        return str(self._local(rel)) if self.is_local else self._p(rel)

    def join(self, rel: str = "") -> str:
        """The full location of `rel`, for messages (a local path, or the URI with `/rel`)."""
        rel = self._rel(rel)
        if self.is_local:
            return str(self.local_root / rel) if rel else str(self.local_root)
        return f"{self.uri.rstrip('/')}/{rel}" if rel else self.uri

    def __repr__(self) -> str:
        return f"Storage({self.uri!r})"

    def __str__(self) -> str:
        return self.uri

    # -- paths -------------------------------------------------------------------------------------

    def _rel(self, rel: str | os.PathLike[str]) -> str:
        text = str(rel).replace("\\", "/")
        parts = [p for p in PurePosixPath(text).parts if p not in ("", ".")]
        if text.startswith("/") or ".." in parts:
            raise StorageError(f"{self.uri}: {str(rel)!r} is not a relative path inside the storage root")
        return "/".join(parts)

    def _local(self, rel: str) -> Path:
        rel = self._rel(rel)
        return self.local_root / rel if rel else self.local_root

    def _p(self, rel: str) -> str:
        rel = self._rel(rel)
        return f"{self.root}/{rel}" if rel else self.root

    def _error(self, rel: str, doing: str, exc: BaseException) -> StorageError:
        kind = StorageFileNotFoundError if isinstance(exc, FileNotFoundError) else StorageError
        detail = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc) or type(exc).__name__
        return kind(f"{self.join(rel)}: cannot {doing}: {detail}")

    # -- reading -----------------------------------------------------------------------------------

    def _ask(self, rel: str, doing: str, local: Callable[[Path], _T], remote: Callable[[str], _T]) -> _T:
        """`local(path)` or `remote(fs path)` of `rel`; whatever either raises becomes a `StorageError`
        naming `rel` and what was being done."""
        try:
            return local(self._local(rel)) if self.is_local else remote(self._p(rel))
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(rel, doing, exc) from exc

    def exists(self, rel: str) -> bool:
        return self._ask(rel, "check whether it exists", Path.exists, lambda p: bool(self.fs.exists(p)))

    def isdir(self, rel: str) -> bool:
        return self._ask(rel, "check whether it is a folder", Path.is_dir, lambda p: bool(self.fs.isdir(p)))

    def size(self, rel: str) -> int:
        return self._ask(rel, "read its size", lambda p: p.stat().st_size, lambda p: int(self.fs.size(p)))

    def open(self, rel: str, mode: str = "rb") -> IO[Any]:
        """An open file. Writing through it is NOT atomic: prefer `write_*` / `put_file` / `staged_dir`."""
        try:
            if self.is_local:
                path = self._local(rel)
                if any(c in mode for c in "wax"):
                    path.parent.mkdir(parents=True, exist_ok=True)
                return open(path, mode)
            opened: IO[Any] = self.fs.open(self._p(rel), mode)
            return opened
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(rel, f"open (mode {mode})", exc) from exc

    def read_bytes(self, rel: str) -> bytes:
        with self.open(rel, "rb") as f:
            try:
                data: bytes = f.read()
                return data
            except Exception as exc:
                raise self._error(rel, "read", exc) from exc

    def read_text(self, rel: str, encoding: str = "utf-8") -> str:
        return self.read_bytes(rel).decode(encoding)

    def read_table(self, rel: str, **kwargs: Any) -> pa.Table:
        """A parquet file (`pq.read_table` keyword arguments: columns, schema, filters, …)."""
        try:
            if self.is_local:
                return pq.read_table(self._local(rel), **kwargs)
            return pq.read_table(self._p(rel), filesystem=self.arrow_fs, **kwargs)
        except StorageError:
            raise
        except (OSError, pa.ArrowException) as exc:
            raise self._error(rel, "read the parquet file", exc) from exc

    def read_schema(self, rel: str) -> pa.Schema:
        try:
            if self.is_local:
                return pq.read_schema(self._local(rel))
            return pq.read_schema(self._p(rel), filesystem=self.arrow_fs)
        except StorageError:
            raise
        except (OSError, pa.ArrowException) as exc:
            raise self._error(rel, "read the parquet schema", exc) from exc

    def glob(self, pattern: str) -> list[str]:
        """Relative paths matching `pattern` (fsspec/pathlib glob; `**` recurses), sorted; temporaries
        (any part starting with '.') left out."""
        pattern = self._rel(pattern)
        try:
            if self.is_local:
                found = [p.relative_to(self.local_root).as_posix() for p in self.local_root.glob(pattern)]
            else:
                prefix = self.root.rstrip("/") + "/"
                found = [p[len(prefix) :] if p.startswith(prefix) else p for p in self.fs.glob(prefix + pattern)]
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(pattern, "list files", exc) from exc
        return sorted(p for p in found if not any(part.startswith(".") for part in p.split("/")))

    def listdir(self, rel: str = "") -> list[str]:
        """Names in the folder `rel` (files and folders), sorted; [] when it does not exist."""
        try:
            if self.is_local:
                folder = self._local(rel)
                names = [p.name for p in folder.iterdir()] if folder.is_dir() else []
            else:
                path = self._p(rel)
                if not self.fs.isdir(path):
                    return []
                names = [PurePosixPath(str(p).rstrip("/")).name for p in self.fs.ls(path, detail=False)]
        except StorageError:
            raise
        except FileNotFoundError:
            return []
        except Exception as exc:
            raise self._error(rel, "list the folder", exc) from exc
        return sorted(n for n in names if n and not n.startswith("."))

    def download(self, rel: str, dest: str | os.PathLike[str]) -> Path:
        """Copy `rel` to the local file `dest` (which is overwritten)."""
        dest = Path(dest)
        try:
            if self.is_local:
                shutil.copyfile(self._local(rel), dest)
            else:
                self.fs.get_file(self._p(rel), str(dest))
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(rel, f"download it to {dest}", exc) from exc
        return dest

    @contextmanager
    def local_path(self, rel: str) -> Iterator[Path]:
        """A local file holding `rel`'s bytes, for libraries that need a real file (PyAV, h5py): the file
        itself for a local root, else a temporary download removed when the block ends. Read only."""
        if self.is_local:
            yield self._local(rel)  # not checked: the reader's own error names the file
            return
        folder = Path(tempfile.mkdtemp(prefix="activescale-get-"))
        try:
            yield self.download(rel, folder / (PurePosixPath(self._rel(rel)).name or "file"))
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    # -- writing -----------------------------------------------------------------------------------

    def makedirs(self, rel: str = "") -> None:
        try:
            if self.is_local:
                self._local(rel).mkdir(parents=True, exist_ok=True)
            else:
                self.fs.makedirs(self._p(rel), exist_ok=True)
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(rel, "create the folder", exc) from exc

    def _atomic(self, rel: str, write: Callable[[Any], None], doing: str) -> None:
        """Run `write(target)` on a temporary sibling (a local Path, or an open binary file for other
        filesystems), then move it to `rel`."""
        if not self._rel(rel):
            raise StorageError(f"{self.uri}: cannot {doing} the storage root itself")
        if self.is_local:
            path = self._local(rel)
            tmp = path.with_name(_tmp_name(path.name))
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                write(tmp)
                os.replace(tmp, path)
            except StorageError:
                raise
            except OSError as exc:
                raise self._error(rel, doing, exc) from exc
            finally:
                tmp.unlink(missing_ok=True)
            return
        final, parent, tmp_key = self._remote_staging(rel)
        try:
            self.fs.makedirs(parent, exist_ok=True)
            with self.fs.open(tmp_key, "wb") as f:
                write(f)
            self.fs.mv(tmp_key, final)
        except BaseException as exc:
            self._discard(tmp_key)
            if isinstance(exc, OSError) and not isinstance(exc, StorageError):
                raise self._error(rel, doing, exc) from exc
            raise

    def _remote_staging(self, rel: str) -> tuple[str, str, str]:
        """`rel`'s key on the filesystem, its folder, and a hidden temporary key beside it."""
        final = self._p(rel)
        parent, name = final.rsplit("/", 1)
        return final, parent, f"{parent}/{_tmp_name(name)}"

    def _discard(self, path: str, recursive: bool = False) -> None:
        try:
            if self.fs.exists(path):
                self.fs.rm(path, recursive=recursive)
        except Exception:
            pass

    def write_table(self, table: pa.Table, rel: str, **kwargs: Any) -> None:
        """Write a parquet file atomically (`pq.write_table` keyword arguments)."""

        def write(target: Any) -> None:
            pq.write_table(table, target, **kwargs)

        self._atomic(rel, write, "write the parquet file")

    def write_bytes(self, data: bytes, rel: str) -> None:
        def write(target: Any) -> None:  # a local Path, or an open file of the filesystem
            if isinstance(target, Path):
                target.write_bytes(data)
            else:
                target.write(data)

        self._atomic(rel, write, "write")

    def write_text(self, text: str, rel: str, encoding: str = "utf-8") -> None:
        self.write_bytes(text.encode(encoding), rel)

    def put_file(self, local: str | os.PathLike[str], rel: str, *, link: bool = True) -> None:
        """Place the local file at `rel` atomically: a hard link when `link` and the root is local on the
        same filesystem (no bytes copied), else a copy / upload."""
        local = Path(local)
        if self.is_local:

            def write(tmp: Path) -> None:
                if link:
                    try:
                        os.link(local, tmp)
                        return
                    except OSError:
                        pass
                shutil.copyfile(local, tmp)

            self._atomic(rel, write, f"place {local}")
            return
        final, parent, tmp = self._remote_staging(rel)
        try:
            self.fs.makedirs(parent, exist_ok=True)
            self.fs.put_file(str(local), tmp)
            self.fs.mv(tmp, final)
        except Exception as exc:
            self._discard(tmp)
            raise self._error(rel, f"upload {local}", exc) from exc

    def move(self, rel: str, dest: str) -> None:
        """Rename a file to `dest` (both relative), making `dest`'s folder."""
        try:
            if self.is_local:
                target = self._local(dest)
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self._local(rel), target)
            else:
                self.fs.makedirs(self._p(dest).rsplit("/", 1)[0], exist_ok=True)
                self.fs.mv(self._p(rel), self._p(dest))
        except OSError as exc:
            raise self._error(rel, f"move it to {dest}", exc) from exc

    def remove(self, rel: str, recursive: bool = False, missing_ok: bool = True) -> None:
        """Delete a file (or, with `recursive`, a folder and everything in it)."""
        try:
            if self.is_local:
                path = self._local(rel)
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path) if recursive else path.rmdir()
                else:
                    path.unlink()
            else:
                key = self._p(rel)
                if not self.fs.exists(key):
                    raise FileNotFoundError(2, "no such file or folder")
                self.fs.rm(key, recursive=recursive)
        except FileNotFoundError as exc:
            if not missing_ok:
                raise self._error(rel, "delete", exc) from exc
        except StorageError:
            raise
        except Exception as exc:
            raise self._error(rel, "delete", exc) from exc

    @contextmanager
    def staged_dir(self, rel: str) -> Iterator[Path]:
        """A local temporary folder; when the block succeeds it replaces the folder `rel` whole, when it
        raises nothing is left. Locally it is a hidden sibling of `rel` (so hard links into it work) and the
        swap is two renames; elsewhere see the module docstring (files appear whole, the folder not at once)."""
        if not self._rel(rel):
            raise StorageError(f"{self.uri}: cannot replace the storage root itself")
        if self.is_local:
            with local_staged_dir(self._local(rel)) as tmp:
                yield tmp
            return
        tmp = Path(tempfile.mkdtemp(prefix="activescale-stage-"))
        try:
            yield tmp
            self._replace_remote_dir(rel, tmp)
        finally:
            shutil.rmtree(tmp, ignore_errors=True)

    def _replace_remote_dir(self, rel: str, local: Path) -> None:
        final, _, staging = self._remote_staging(rel)
        files = sorted(p.relative_to(local).as_posix() for p in local.rglob("*") if p.is_file())
        try:
            self.fs.makedirs(staging, exist_ok=True)
            for f in files:  # 1. everything uploaded before the old folder is touched
                self.fs.put_file(str(local / f), f"{staging}/{f}")
            if self.fs.exists(final):  # 2. the old folder goes
                self.fs.rm(final, recursive=True)
            self.fs.makedirs(final, exist_ok=True)
            for f in files:  # 3. each file moves in whole
                self.fs.mv(f"{staging}/{f}", f"{final}/{f}")
        except Exception as exc:
            raise self._error(rel, "upload the folder", exc) from exc
        finally:
            self._discard(staging, recursive=True)


def current_umask() -> int:
    """This process's umask (read from /proc where it is there: setting it to read it races with threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def local_staged_dir(final: Path) -> Iterator[Path]:
    """Yield a temporary sibling folder; on success it replaces `final` whole, on error it vanishes.
    The folder gets the mode `mkdir` would give it (0777 less the umask), not mkdtemp's private 0700.
    It is held (`staging_folder`) while the block runs, so `sweep_stale_staging` leaves it alone."""
    final.parent.mkdir(parents=True, exist_ok=True)
    with staging_folder(final.parent, f".{final.name}.") as tmp:
        yield tmp
        old = None
        if final.exists():
            old = final.with_name(f".{final.name}.{uuid.uuid4().hex}.old")
            os.replace(final, old)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


STAGING_SUFFIX = ".tmp"
_UNHELD_SUFFIX = ".new"  # a staging folder's name until its lock is taken (never swept)


@contextmanager
def staging_folder(parent: Path, prefix: str) -> Iterator[Path]:
    """A new folder `parent/<prefix>XXXXXXXX.tmp`, held with an exclusive `flock` while the block runs
    and removed after it unless the block moved it away. A process killed meanwhile (Ctrl-C kills
    the workers, SIGKILL, OOM) leaves it unheld: `sweep_stale_staging` then removes it. The folder is
    made under another name and renamed once held, so no sweep can find it before it is held."""
    fresh = Path(tempfile.mkdtemp(prefix=prefix, suffix=_UNHELD_SUFFIX, dir=parent))
    held = os.open(fresh, os.O_RDONLY)
    tmp = fresh.with_name(fresh.name.removesuffix(_UNHELD_SUFFIX) + STAGING_SUFFIX)
    try:
        fcntl.flock(held, fcntl.LOCK_EX)  # the lock is the folder's (its inode): it follows the rename
        os.chmod(fresh, 0o777 & ~current_umask())
        os.rename(fresh, tmp)
        yield tmp
    finally:
        for leftover in (fresh, tmp):  # gone already where the block moved it into place
            shutil.rmtree(leftover, ignore_errors=True)
        os.close(held)


def sweep_stale_staging(parent: Path) -> int:
    """Remove the staging folders (`staging_folder`'s) in `parent` that no live process holds: what a
    killed run left. Only folders named as `staging_folder` names them are tried, each locked before
    it is removed, so another run's folder in use is never touched. Returns how many went."""
    try:
        with os.scandir(parent) as entries:  # streamed: a folder of a million episodes is not held
            return sum(_remove_if_stale(entry) for entry in entries if _is_staging(entry.name))
    except OSError:
        return 0


_STAGING_NAME = re.compile(r"\..+\.[a-z0-9_]{8}" + re.escape(STAGING_SUFFIX))  # mkdtemp's 8 random characters


def _is_staging(name: str) -> bool:
    return bool(_STAGING_NAME.fullmatch(name))


def _remove_if_stale(entry: os.DirEntry[str]) -> bool:
    """Remove the staging folder `entry` if no live process holds it (see `sweep_stale_staging`)."""
    try:
        if not entry.is_dir(follow_symlinks=False):
            return False
        held = os.open(entry.path, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:  # held: a live process is writing it
        os.close(held)
        return False
    shutil.rmtree(entry.path, ignore_errors=True)
    os.close(held)
    return True
