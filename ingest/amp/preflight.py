"""A bag file's structure checked from a few of its bytes, before rosbags reads it.

rosbags trusts what a file says about itself: on a zero-filled `.bag` its ROS 1 reader looks for the
end of the first line (`readline`) through the whole file, gigabytes of memory and minutes before it
fails, and a length field of garbage makes it read up to 4 GiB at once. `check_bag_file` reads only
the magic, the header and the index records (each length bounded by the file's size and a cap) and
raises `BagReadError` naming the file and what is wrong, in milliseconds, with bounded memory.

- ROS 1 (`#ROSBAG V2.0\\n`): the bag header record (op 0x03: index position, connection and chunk
  counts), then the index at its end: `conn_count` connection records (op 0x07) and `chunk_count`
  chunk-info records (op 0x06), each chunk's header inside the file.
- MCAP (`\\x89MCAP0\\r\\n` at both ends): the header record (op 0x01), the footer (op 0x02) and its
  summary offset; the first record after the header and at the summary start has a real opcode.
- SQLite (`SQLite format 3\\0`, rosbag2's `.db3`): the header's page size.
"""

import struct
from pathlib import Path

from ingest.amp.errors import BagReadError
from ingest.errors import git_lfs_pointer

ROS1_MAGIC = b"#ROSBAG V2.0\n"
MCAP_MAGIC = b"\x89MCAP0\r\n"
SQLITE_MAGIC = b"SQLite format 3\x00"
MAGICS = {
    ".bag": (ROS1_MAGIC, "a ROS 1 bag"),
    ".mcap": (MCAP_MAGIC, "an MCAP file"),
    ".db3": (SQLITE_MAGIC, "a SQLite database (rosbag2)"),
}
MAX_RECORD_HEADER = 1 << 20  # bytes: a ROS 1 record header (field names and values) is tens of bytes
MAX_INDEX_RECORDS = 10_000_000  # connections + chunks a bag header may claim
MCAP_FOOTER = 37  # op (1) + length (8) + summary start (8) + summary offset start (8) + crc (4) + magic (8)
MCAP_OPCODES = range(0x01, 0x10)


def check_bag_file(path: Path) -> None:
    """Raise `BagReadError` (naming `path`) unless its first bytes and header are those of its kind."""
    path = Path(path)
    if path.suffix not in MAGICS:
        return
    magic, kind = MAGICS[path.suffix]
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            head = f.read(len(magic))
            if head != magic:
                raise BagReadError(_not_magic(path, head, size, magic, kind), path=str(path))
            {".bag": _check_ros1, ".mcap": _check_mcap, ".db3": _check_sqlite}[path.suffix](f, size)
    except _Damaged as exc:
        raise BagReadError(f"cannot open bag ({kind[kind.index(' ') + 1 :]}): {exc}", path=str(path)) from None
    except OSError as exc:
        raise BagReadError(f"cannot read the file: {exc.strerror or exc}", path=str(path)) from exc


def check_bag(path: Path) -> None:
    """`check_bag_file` for a bag file, or for every bag file of a rosbag2 folder."""
    path = Path(path)
    files = sorted(p for p in path.iterdir() if p.is_file()) if path.is_dir() else [path]
    for file in files:
        check_bag_file(file)


class _Damaged(Exception):
    """What is wrong with a file whose magic is right (becomes a BagReadError)."""


def _not_magic(path: Path, head: bytes, size: int, magic: bytes, kind: str) -> str:
    if size == 0:
        return f"the file is empty (expected {kind})"
    if pointer := git_lfs_pointer(path):
        return pointer
    what = "only zero bytes" if not head.strip(b"\0") else f"{head!r}"
    return f"not {kind}: it starts with {what}, not {magic!r} ({size:,} bytes)"


def _read_exact(f, offset: int, count: int, size: int, what: str) -> bytes:
    if offset < 0 or count < 0 or offset + count > size:
        raise _Damaged(
            f"truncated or corrupt: {what} at byte {offset:,} ({count:,} bytes) is past the end ({size:,} bytes)"
        )
    f.seek(offset)
    data = f.read(count)
    if len(data) != count:
        raise _Damaged(f"truncated: {what} at byte {offset:,} is cut short")
    return data


def _uint32(f, offset: int, size: int, what: str) -> int:
    return struct.unpack("<I", _read_exact(f, offset, 4, size, what))[0]


def _ros1_record(f, offset: int, size: int, op: int, what: str) -> tuple[dict[str, bytes], int]:
    """The header fields of the ROS 1 record at `offset` (op checked) and the offset after it."""
    header_len = _uint32(f, offset, size, what)
    if header_len > MAX_RECORD_HEADER:
        raise _Damaged(f"{what} at byte {offset:,} claims a {header_len:,}-byte header")
    raw = _read_exact(f, offset + 4, header_len, size, what)
    fields, pos = {}, 0
    while pos + 4 <= len(raw):
        (field_len,) = struct.unpack_from("<I", raw, pos)
        name, sep, value = raw[pos + 4 : pos + 4 + field_len].partition(b"=")
        if not sep or pos + 4 + field_len > len(raw):
            raise _Damaged(f"{what} at byte {offset:,} has a malformed header")
        fields[name.decode("latin-1")] = value
        pos += 4 + field_len
    if fields.get("op") != bytes([op]):
        raise _Damaged(f"{what} expected at byte {offset:,}, found {'zero bytes' if not raw else 'another record'}")
    data_at = offset + 4 + header_len
    data_len = _uint32(f, data_at, size, what)
    if data_at + 4 + data_len > size:
        raise _Damaged(
            f"truncated or corrupt: {what} at byte {offset:,} claims {data_len:,} bytes past the end of the file"
        )
    return fields, data_at + 4 + data_len


def _field(fields: dict[str, bytes], name: str, fmt: str, what: str) -> int:
    try:
        return struct.unpack(fmt, fields[name])[0]
    except (KeyError, struct.error):
        raise _Damaged(f"{what} has no valid {name}") from None


def _check_ros1(f, size: int) -> None:
    header, _ = _ros1_record(f, len(ROS1_MAGIC), size, 0x03, "the bag header record")
    index_pos = _field(header, "index_pos", "<Q", "the bag header")
    conn_count = _field(header, "conn_count", "<I", "the bag header")
    chunk_count = _field(header, "chunk_count", "<I", "the bag header")
    if index_pos == 0:
        raise _Damaged("it is not indexed (the recorder did not close it): run `rosbag reindex` on it")
    if not len(ROS1_MAGIC) < index_pos <= size:
        raise _Damaged(
            f"truncated or corrupt: its index should start at byte {index_pos:,}, the file has {size:,} bytes"
        )
    if conn_count + chunk_count > MAX_INDEX_RECORDS:
        raise _Damaged(f"its header claims {conn_count:,} connections and {chunk_count:,} chunks")
    pos = index_pos
    for i in range(conn_count):
        _, pos = _ros1_record(f, pos, size, 0x07, f"connection record {i + 1} of {conn_count}")
    for i in range(chunk_count):
        what = f"chunk info record {i + 1} of {chunk_count}"
        fields, pos = _ros1_record(f, pos, size, 0x06, what)
        chunk_pos = _field(fields, "chunk_pos", "<Q", what)
        if not len(ROS1_MAGIC) < chunk_pos < index_pos:
            raise _Damaged(f"{what} places a chunk at byte {chunk_pos:,}, outside the data section")
        here = f.tell()
        _, chunk_end = _ros1_record(f, chunk_pos, size, 0x05, f"chunk {i + 1} of {chunk_count}")
        if chunk_end > index_pos:
            raise _Damaged(f"chunk {i + 1} of {chunk_count} at byte {chunk_pos:,} runs into the index")
        f.seek(here)


def _check_mcap(f, size: int) -> None:
    start = len(MCAP_MAGIC)
    if size < start + 9 + MCAP_FOOTER:
        raise _Damaged(f"it is {size:,} bytes, too short for a header and a footer")
    op, length = struct.unpack("<BQ", _read_exact(f, start, 9, size, "the header record"))
    if op != 0x01 or length > MAX_RECORD_HEADER:
        raise _Damaged(f"the header record at byte {start} is op {op:#04x} of {length:,} bytes")
    first = start + 9 + length
    footer = _read_exact(f, size - MCAP_FOOTER, MCAP_FOOTER, size, "the footer")
    if footer[-8:] != MCAP_MAGIC:
        raise _Damaged("truncated: it does not end with the MCAP magic (cut short, or the recorder did not close it)")
    if footer[0] != 0x02:
        raise _Damaged("its footer record is missing")
    summary_start, summary_offsets = struct.unpack_from("<QQ", footer, 9)
    if not all(x == 0 or first <= x <= size - MCAP_FOOTER for x in (summary_start, summary_offsets)):
        raise _Damaged(f"its footer points at byte {max(summary_start, summary_offsets):,}, outside the file")
    for offset, what in ((first, "the first record"), (summary_start, "the summary")):
        if offset and offset < size - MCAP_FOOTER:
            (op,) = _read_exact(f, offset, 1, size, what)
            if op not in MCAP_OPCODES:
                raise _Damaged(f"{what} at byte {offset:,} has opcode {op:#04x} (zero-filled or damaged)")


def _check_sqlite(f, size: int) -> None:
    header = _read_exact(f, 0, 100, size, "the database header")
    (page_size,) = struct.unpack_from(">H", header, 16)
    page_size = 65536 if page_size == 1 else page_size
    if page_size < 512 or page_size & (page_size - 1):
        raise _Damaged(f"its header gives a page size of {page_size}")
