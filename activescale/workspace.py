"""The workspace folder (ARCHITECTURE.md §3): catalog, frame tables and media of ingested episodes.

Every write is atomic (temporary name in the same folder, then rename), so a crash leaves either the
old file or the new one, never half of one.
"""

import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterable
from contextlib import contextmanager
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

import schemas

DEFAULT_WORKSPACE = "workspace"
_ID_PART = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,199}$")


class WorkspaceError(RuntimeError):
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
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._-") or "episode"
    return cleaned[:200]


def unique_native_ids(paths: list[Path], label=lambda p: p.name) -> dict[Path, str]:
    """Native ids from `label(path)`; paths sharing one get their parent folders' names prefixed
    ("shelf-ep1", "kitchen-ep1") until every id is unique, made safe with `safe_native_id`."""
    depth = dict.fromkeys(paths, 0)

    def name(path: Path) -> str:
        parents = [p.name for p in path.parents if p.name][: depth[path]][::-1]
        return safe_native_id("-".join([*parents, label(path)]))

    while True:
        names = {p: name(p) for p in paths}
        values = list(names.values())
        clashes = {n for n in values if values.count(n) > 1}
        deeper = [p for p in paths if names[p] in clashes and depth[p] < len(p.parents)]
        if not clashes or not deeper:
            return names
        for p in deeper:
            depth[p] += 1


def workspace_root(path: str | os.PathLike | None) -> Path:
    return Path(path or os.environ.get("ACTIVESCALE_WORKSPACE") or DEFAULT_WORKSPACE)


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
def staged_dir(final: Path):
    """Yield a temporary sibling folder; on success it replaces `final` whole, on error it vanishes."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = None
    if final.exists():
        old = final.with_name(f".{final.name}.{uuid.uuid4().hex}.old")
        os.replace(final, old)
    os.replace(tmp, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


class Workspace:
    def __init__(self, root: str | os.PathLike | None = None) -> None:
        self.root = workspace_root(root)

    @property
    def episodes_path(self) -> Path:
        return self.root / "catalog" / "episodes.parquet"

    @property
    def failures_path(self) -> Path:
        return self.root / "catalog" / "failures.parquet"

    def frames_relpath(self, episode_id: str) -> str:
        source, native = split_episode_id(episode_id)
        return f"frames/{source}/{native}.parquet"

    def media_relpath(self, episode_id: str) -> str:
        source, native = split_episode_id(episode_id)
        return f"media/{source}/{native}"

    def path(self, relpath: str) -> Path:
        return self.root / relpath

    # -- catalog ---------------------------------------------------------------------------------

    def episodes(self) -> pa.Table:
        if not self.episodes_path.exists():
            return schemas.EPISODE.empty_table()
        try:
            return pq.read_table(self.episodes_path, schema=schemas.EPISODE)
        except (pa.ArrowException, OSError) as exc:
            raise WorkspaceError(f"{self.episodes_path}: unreadable catalog: {exc}") from exc

    def failures(self) -> pa.Table:
        if not self.failures_path.exists():
            return schemas.FAILURE.empty_table()
        return pq.read_table(self.failures_path, schema=schemas.FAILURE)

    def known_hashes(self) -> dict[str, str]:
        table = self.episodes().select(["episode_id", "content_hash"]).to_pylist()
        return {r["episode_id"]: r["content_hash"] for r in table}

    def upsert_episodes(self, rows: Iterable[dict]) -> None:
        """Add or replace catalog rows by episode id (kept sorted by id)."""
        rows = list(rows)
        if not rows:
            return
        new = {r["episode_id"]: r for r in rows}
        kept = [r for r in self.episodes().to_pylist() if r["episode_id"] not in new]
        merged = sorted([*kept, *new.values()], key=lambda r: r["episode_id"])
        atomic_write_table(pa.Table.from_pylist(merged, schema=schemas.EPISODE), self.episodes_path)

    def update_failures(self, failed: Iterable[dict], succeeded_inputs: Iterable[str]) -> None:
        """Record new failures; forget old ones for inputs that now failed again or succeeded."""
        failed = list(failed)
        drop = {r["input_path"] for r in failed} | set(succeeded_inputs)
        if not failed and not drop:
            return
        existing = self.failures().to_pylist()
        kept = [r for r in existing if r["input_path"] not in drop]
        if not failed and len(kept) == len(existing):
            return
        atomic_write_table(pa.Table.from_pylist([*kept, *failed], schema=schemas.FAILURE), self.failures_path)
