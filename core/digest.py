"""The content hash of an input: the skip-if-unchanged key every converter stores in the catalog."""

import hashlib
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
