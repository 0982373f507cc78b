"""Finding and opening bags: ROS 1 `.bag`, ROS 2 bag folders, bare `.mcap` and `.db3` files.

Reading goes through rosbags' `AnyReader`, which handles all four and registers message types from
the definitions each bag embeds (ROS 2 Humble definitions as a fallback for bags without them).
"""

import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.typesys import Stores, get_typestore

from ingest.amp.errors import BagReadError
from ingest.errors import InputNotFoundError

BAG_SUFFIXES = (".bag", ".mcap", ".db3")


def is_rosbag2_folder(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()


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
def open_bag(path: Path) -> Iterator[AnyReader]:
    """Open one episode's bag; errors name the file and say what is wrong."""
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    try:
        reader = AnyReader([Path(path)], default_typestore=typestore)
        reader.open()
    except (AnyReaderError, Exception) as exc:  # rosbags raises several unrelated types
        raise BagReadError(f"cannot open bag: {type(exc).__name__}: {exc}", path=str(path)) from exc
    try:
        yield reader
    finally:
        reader.close()
