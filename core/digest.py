"""Content hashes: of an input (the skip-if-unchanged key every converter stores in the catalog) and of
one file (a workspace video's, recorded at ingest; a shard file's, recorded at export)."""

import hashlib
import os
from collections.abc import Callable, Iterable
from typing import BinaryIO

CHUNK_BYTES = 8 << 20  # read in 8 MiB pieces: a 40 GB bag is hashed without being held in memory


def sha256_digest(parts: Iterable[tuple[str, Callable[[], BinaryIO]]]) -> str:
    """`sha256:<hex>` over each part's name then its bytes, in the order given: renaming, reordering
    or editing any input changes it. Each part's opener is called once and its stream closed."""
    digest = hashlib.sha256()
    for name, opener in parts:
        digest.update(name.encode())
        with opener() as stream:
            while chunk := stream.read(CHUNK_BYTES):
                digest.update(chunk)
    return f"sha256:{digest.hexdigest()}"


def file_sha256(path: str | os.PathLike[str]) -> str:
    """The hex sha256 of one file's bytes, streamed."""
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()
