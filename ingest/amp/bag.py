"""Finding and opening bags: ROS 1 `.bag`, ROS 2 bag folders, bare `.mcap` and `.db3` files.

Reading goes through rosbags' `AnyReader`, which handles all four and registers message types from
the definitions each bag embeds (ROS 2 Humble definitions as a fallback for bags without them).
"""

import os
import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING

from ingest.amp.errors import BagReadError
from ingest.amp.preflight import check_bag
from ingest.errors import InputNotFoundError

if TYPE_CHECKING:  # rosbags is imported where a bag is opened: the command line starts without it
    from rosbags.highlevel import AnyReader

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


SPLIT_GAP_NS = 1_000_000_000  # split files of one recording follow each other within this


def split_files(folder: Path) -> list[Path]:
    """The split files of one rosbag2 recording in `folder` (no metadata.yaml), in order, else [].

    rosbag2 names them `<bag>_<n>.mcap|.db3` after the bag folder. Where metadata.yaml is lost (or
    never written: a recorder killed) they are still one recording, as `ros2 bag reindex` rebuilds
    it. A folder renamed since: files `<stem>_0`, `<stem>_1`, … (only those) whose recordings follow
    each other in time (each starts within `SPLIT_GAP_NS` of the previous end) are one recording too;
    otherwise they are separate episodes."""
    pattern = re.compile(r"(.+)_(\d+)\.(mcap|db3)")
    bags = [p for p in folder.iterdir() if p.is_file() and p.suffix in BAG_SUFFIXES]
    matches = [(m[1], int(m[2]), p) for p in bags if (m := pattern.fullmatch(p.name))]
    if not matches or len(matches) != len(bags) or len({stem for stem, _, _ in matches}) != 1:
        return []
    ordered = [p for _, _, p in sorted(matches, key=lambda t: t[1])]
    if sorted(n for _, n, _ in matches) != list(range(len(matches))):
        return []
    if matches[0][0] == folder.name:
        return ordered
    return ordered if len(ordered) > 1 and _follow_each_other(ordered) else []


def _follow_each_other(files: list[Path]) -> bool:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    spans = []
    for file in files:
        try:
            check_bag(file)  # a few bytes first: rosbags would read a zero-filled file whole
            with AnyReader([file], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
                spans.append((reader.start_time, reader.end_time))
        except Exception:  # an unreadable file: not evidence of one recording  # noqa: BLE001
            return False
    return all(0 <= nxt[0] - prev[1] <= SPLIT_GAP_NS for prev, nxt in zip(spans, spans[1:]))


def is_rosbag2_folder(path: Path) -> bool:
    """A rosbag2 bag folder: one with metadata.yaml, or one holding split files named after it."""
    return path.is_dir() and ((path / "metadata.yaml").is_file() or bool(split_files(path)))


def find_bags(paths: list[str | Path]) -> list[Path]:
    """Every episode under `paths`: bag files and rosbag2 folders, searched recursively."""
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise InputNotFoundError(f"{path}: no such file or folder")
        if path.is_file():
            if path.suffix not in BAG_SUFFIXES:
                raise BagReadError(f"not a bag (expected {', '.join(BAG_SUFFIXES)})", path=str(path))
            found.append(path)
            continue
        if is_rosbag2_folder(path):
            found.append(path)
            continue
        for folder, dirs, files in os.walk(path):
            here = Path(folder)
            # A rosbag2 folder is one episode: take it whole, do not descend into its files.
            bag_dirs = [d for d in dirs if is_rosbag2_folder(here / d)]
            found.extend(here / d for d in bag_dirs)
            dirs[:] = sorted(d for d in dirs if d not in bag_dirs and not d.startswith("."))
            found.extend(here / f for f in files if Path(f).suffix in BAG_SUFFIXES)
    return sorted(set(found))


def bag_files(path: Path) -> list[Path]:
    """The files whose bytes make up the episode (for content hashing)."""
    if path.is_dir():
        return sorted(p for p in path.iterdir() if p.is_file())
    return [path]


@contextmanager
def open_bag(path: Path) -> Iterator["AnyReader"]:
    """Open one episode's bag; errors name the file and say what is wrong."""
    from rosbags.highlevel import AnyReader, AnyReaderError
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(Stores.ROS2_HUMBLE)
    path = Path(path)
    # Without metadata.yaml, a split folder is read as its files, in order, merged by time.
    files = split_files(path) if path.is_dir() and not (path / "metadata.yaml").is_file() else [path]
    for file in files:
        check_bag(file)  # magic and header from a few bytes, before rosbags trusts what they say
    try:
        reader = AnyReader(files, default_typestore=typestore)
        reader.open()
    except (AnyReaderError, Exception) as exc:  # rosbags raises several unrelated types
        raise BagReadError(f"cannot open bag: {type(exc).__name__}: {exc}", path=str(path)) from exc
    reader.typestore = _shared_typestore(reader.typestore)
    try:
        yield reader
    finally:
        reader.close()


_TYPESTORES: dict[str, object] = {}  # the message types a bag embeds → one typestore per process


def _shared_typestore(typestore):
    """The typestore of an earlier bag that embeds the same type definitions, else this one.

    rosbags generates each type's deserializer on first use, per typestore, and a reader makes a new
    typestore for every bag: ≈40 ms of a 3 s bag's ingest. Bags of one rig embed identical types."""
    key = repr(sorted(typestore.fielddefs.items()))
    if key not in _TYPESTORES and len(_TYPESTORES) >= 16:
        _TYPESTORES.pop(next(iter(_TYPESTORES)))
    return _TYPESTORES.setdefault(key, typestore)
