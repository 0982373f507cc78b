"""Finding the files of each AgiBot World episode, in extracted folders or in the Hub's `.tar` shards.

A release is indexed by the path *pattern* of each file, wherever it sits under ROOT or inside a tar:
`.../<task>/<episode>/videos/<name>.mp4`, `.../<task>/<episode>/proprio_stats.h5`,
`.../<task>/<episode>/[parameters/]camera/<name>.json` (both `parameters/` nestings seen in the wild;
robot_formats.md §1.2), and `task_info/task_<id>.json`. Tar members are never extracted by their own
names: a member is read through a bounded window on the tar file at its recorded offset, and copied to
a path the converter chooses. Members whose names are absolute, climb out with `..`, or are links are
refused (`tarfile.data_filter`, the standard library's extraction policy) and reported for their episode.
"""

import io
import json
import os
import re
import tarfile
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import BinaryIO

from ingest.errors import InputNotFoundError, git_lfs_pointer

_VIDEO = re.compile(r"(?:^|/)(?:(\d+)/)?(\d+)/videos/([^/]+\.mp4)$")
_PROPRIO = re.compile(r"(?:^|/)(?:(\d+)/)?(\d+)/(proprio_stats\.h5|proprio_states\.h5)$")
_PARAMS = re.compile(r"(?:^|/)(?:(\d+)/)?(\d+)/(?:parameters/)?camera/([^/]+\.json)$")
_TASK_INFO = re.compile(r"(?:^|/)task_info/task_(\d+)\.json$|^task_(\d+)\.json$")


@dataclass(frozen=True)
class FileRef:
    """A file on disk, or a byte range of a tar shard (an uncompressed member)."""

    path: str
    member: str | None = None
    offset: int = 0
    size: int = -1

    @property
    def label(self) -> str:
        return f"{self.path}:{self.member}" if self.member else self.path

    @property
    def name(self) -> str:
        return PurePosixPath(self.member or self.path).name

    def open(self) -> BinaryIO:
        if self.member is None:
            return open(self.path, "rb")
        return io.BufferedReader(_Window(self.path, self.offset, self.size), buffer_size=1 << 20)

    @property
    def nbytes(self) -> int:
        return os.path.getsize(self.path) if self.member is None else self.size

    def read_bytes(self) -> bytes:
        with self.open() as f:
            return f.read()

    def identity(self) -> str:
        """Cheap change detector: path, member, size and mtime (content hashing is the caller's choice)."""
        st = os.stat(self.path)
        return f"{self.label}:{self.size if self.member else st.st_size}:{st.st_mtime_ns}"


class _Window(io.RawIOBase):
    """A read-only, seekable view of bytes [offset, offset + size) of a file."""

    def __init__(self, path: str, offset: int, size: int) -> None:
        self._file = open(path, "rb")
        self._start, self._size, self._pos = offset, size, 0

    def readable(self) -> bool:
        return True

    def seekable(self) -> bool:
        return True

    def tell(self) -> int:
        return self._pos

    def seek(self, pos: int, whence: int = io.SEEK_SET) -> int:
        base = {io.SEEK_SET: 0, io.SEEK_CUR: self._pos, io.SEEK_END: self._size}[whence]
        self._pos = max(0, base + pos)
        return self._pos

    def readinto(self, buffer) -> int:
        remaining = self._size - self._pos
        if remaining <= 0:
            return 0
        view = memoryview(buffer)[: min(len(buffer), remaining)]
        self._file.seek(self._start + self._pos)
        got = self._file.readinto(view)
        self._pos += got
        return got

    def close(self) -> None:
        self._file.close()
        super().close()


@dataclass
class EpisodeFiles:
    task_id: int | None
    episode_id: int
    proprio: FileRef | None = None
    videos: dict[str, FileRef] = field(default_factory=dict)  # file stem -> ref
    camera_params: dict[str, FileRef] = field(default_factory=dict)  # file name -> ref
    unsafe_members: list[str] = field(default_factory=list)  # refused tar members naming this episode


@dataclass
class ReleaseIndex:
    # by (task id, episode id): AgiBot's episode ids are unique within a task only
    episodes: dict[tuple[int | None, int], EpisodeFiles] = field(default_factory=dict)
    task_info: dict[int, FileRef] = field(default_factory=dict)
    unsafe_unplaced: dict[str, list[str]] = field(default_factory=dict)  # tar -> refused members naming no episode
    unreadable: dict[str, str] = field(default_factory=dict)  # tar -> why it cannot be read

    def episode(self, task: str | None, episode: str) -> EpisodeFiles:
        """The files of episode `episode` of task `task`; a path that names no task belongs to the one
        episode of that id (the tasks' files name it), else to a task-less entry."""
        eid = int(episode)
        if not task:
            same = [ep for (_, e), ep in self.episodes.items() if e == eid]
            if len(same) == 1:
                return same[0]
            return self.episodes.setdefault((None, eid), EpisodeFiles(None, eid))
        key = (int(task), eid)
        if key not in self.episodes:
            orphan = self.episodes.pop((None, eid), None)  # files seen before without their task
            if orphan is not None:
                orphan.task_id = key[0]
            self.episodes[key] = orphan or EpisodeFiles(key[0], eid)
        return self.episodes[key]

    def add(self, rel: str, ref: FileRef) -> bool:
        """File `ref` at relative path `rel`; False if it is none of the known kinds."""
        if m := _VIDEO.search(rel):
            self.episode(m[1], m[2]).videos[PurePosixPath(m[3]).stem] = ref
        elif m := _PROPRIO.search(rel):
            self.episode(m[1], m[2]).proprio = ref
        elif m := _PARAMS.search(rel):
            self.episode(m[1], m[2]).camera_params[m[3]] = ref
        elif m := _TASK_INFO.search(rel):
            self.task_info[int(m[1] or m[2])] = ref
        else:
            return False
        return True

    def refuse(self, tar: str, member: str, why: str) -> None:
        self._refused(tar, member, f"{tar}: tar member {member!r} refused ({why})")

    def _refused(self, where: str, rel: str, message: str) -> None:
        """`message` for the episode `rel` names, else for `where` (a shard, a linked folder) itself."""
        for pattern in (_VIDEO, _PROPRIO, _PARAMS):
            if m := pattern.search(rel.replace("\\", "/")):
                self.episode(m[1], m[2]).unsafe_members.append(message)
                return
        self.unsafe_unplaced.setdefault(where, []).append(message)

    def refuse_link(self, link: Path, rel: str, root: Path) -> None:
        """A file or folder under ROOT that is a link to outside it: not read, reported."""
        self._refused(str(link), rel, f"{link} is a link to {link.resolve()}, outside {root.resolve()}: not read")


TAR_BLOCK = 512
END_SLACK = 64 * 1024  # bytes a tar writer may leave after its end-of-archive blocks (record padding)


class ShardError(ValueError):
    """A `.tar` shard that is not a tar archive (its first header) or ends early (zeros after a part)."""


def check_tar_header(tar_path: Path) -> None:
    """The shard's first 512-byte header is a tar header (checksum right), read before tarfile: a
    zero-filled file is an empty archive to tarfile, whose episodes would silently be missing."""
    with open(tar_path, "rb") as f:
        head = f.read(TAR_BLOCK)
    if len(head) < TAR_BLOCK:
        raise ShardError(f"it holds {len(head)} bytes, less than one tar header")
    if not any(head):
        raise ShardError(
            "its first 512 bytes are zeros where a tar header should be (a zero-filled or preallocated, "
            "never-finished download)"
        )
    try:
        tarfile.TarInfo.frombuf(head, tarfile.ENCODING, "surrogateescape")
    except tarfile.HeaderError as exc:  # bad checksum: not a tar at all
        raise ShardError(f"its first 512 bytes are not a tar header ({exc}); magic {head[257:263]!r}") from None


def _scan_tar(index: ReleaseIndex, tar_path: Path, prefix: str) -> None:
    dest = str(tar_path.parent)
    shard_bytes = tar_path.stat().st_size
    check_tar_header(tar_path)
    with tarfile.open(tar_path, "r:") as tar:  # uncompressed only: members are read in place
        for member in tar:
            if member.name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", member.name):
                # data_filter would quietly strip the root; a shard that names absolute paths is refused.
                index.refuse(str(tar_path), member.name, "absolute member name")
                continue
            try:
                tarfile.data_filter(member, dest)
            except tarfile.FilterError as exc:
                index.refuse(str(tar_path), member.name, f"{type(exc).__name__}: {exc}")
                continue
            if not member.isfile():
                continue
            if member.offset_data + member.size > shard_bytes:  # checked before anything is read or allocated
                index.refuse(str(tar_path), member.name, f"declares {member.size} bytes, past the end of the shard")
                continue
            ref = FileRef(str(tar_path), member.name, member.offset_data, member.size)
            name = member.name[2:] if member.name.startswith("./") else member.name
            index.add(f"{prefix}/{name}" if prefix else name, ref)
        end = tar.offset  # where tarfile met the end-of-archive (zero) blocks
    if shard_bytes - end > END_SLACK:  # the members found are indexed; the shard itself is reported
        raise ShardError(
            f"its archive ends at byte {end:,} of {shard_bytes:,}: the rest is zeros or not tar (a download "
            "that never finished?); the episodes of that part are missing"
        )


def index_release(roots: list[Path]) -> ReleaseIndex:
    """Every AgiBot file under `roots` (folders, tar shards, or single files)."""
    index = ReleaseIndex()
    for root in roots:
        root = Path(root)
        if not root.exists():
            raise InputNotFoundError(f"{root}: no such file or folder")
        files = [root] if root.is_file() else _release_files(index, root)
        for path in files:
            rel = path.name if root.is_file() else path.relative_to(root).as_posix()
            if path.suffix == ".tar":
                parent = PurePosixPath(rel).parent.as_posix()
                try:
                    _scan_tar(index, path, "" if parent == "." else parent)
                except ShardError as exc:
                    index.unreadable[str(path)] = git_lfs_pointer(path) or (
                        f"{path}: not a readable uncompressed .tar shard: {exc} (re-download it)"
                    )
                except (tarfile.TarError, OSError, EOFError) as exc:  # the other shards go on
                    index.unreadable[str(path)] = git_lfs_pointer(path) or (
                        f"{path}: not a readable uncompressed .tar shard ({type(exc).__name__}: {exc}); "
                        "its episodes are not ingested (re-download it, or extract it)"
                    )
            else:
                index.add(rel, FileRef(str(path)))
    return index


def _release_files(index: ReleaseIndex, root: Path) -> list[Path]:
    """The files under `root`, links into it followed once; a file or folder that is a link to outside
    `root` is refused (`index.refuse_link`) for the episode its path names, or as itself."""
    base, files = root.resolve(), []
    for folder, dirs, names in os.walk(root):
        here = Path(folder)
        for name in [*dirs, *names]:
            path = here / name
            if path.is_symlink() and not path.resolve().is_relative_to(base):
                index.refuse_link(path, path.relative_to(root).as_posix(), root)
            elif name in names and path.is_file():  # a link to a file inside ROOT: read as the file it is
                files.append(path)
    return sorted(files)


TASK_INFO_FILE = "activescale.task_info_file"
LABEL_KEYS = ("label_info", "lable_info")  # the second: a spelling seen in a public Beta description


def load_task_info(ref: FileRef) -> dict[int, dict]:
    """`task_<id>.json` (a list of per-episode dicts) keyed by episode id."""
    entries = json.loads(ref.read_bytes())
    if not isinstance(entries, list):
        raise ValueError(f"{ref.label}: expected a JSON list of episodes")
    # the file each entry came from, for messages about it (`TASK_INFO_FILE` is not an AgiBot key)
    return {int(e["episode_id"]): {**e, TASK_INFO_FILE: ref.label} for e in entries if "episode_id" in e}
