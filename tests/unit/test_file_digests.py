"""export.integrity.file_digests: a file with a known digest is not read while its size is the known one;
one whose size changed, or that has no known digest, is hashed."""

import hashlib

from export.integrity import file_digests


def test_a_known_digest_is_taken_while_the_size_holds_and_a_changed_file_is_hashed(tmp_path):
    (tmp_path / "videos").mkdir()
    (tmp_path / "videos" / "a.mp4").write_bytes(b"a" * 10)
    (tmp_path / "videos" / "b.mp4").write_bytes(b"b" * 12)
    (tmp_path / "info.json").write_text("{}")
    (tmp_path / "record.json").write_text("{}")
    known = {
        "videos/a.mp4": {"bytes": 10, "sha256": "recorded-a"},  # same size: taken as recorded
        "videos/b.mp4": {"bytes": 11, "sha256": "recorded-b"},  # the size changed: hashed
    }
    got = file_digests(tmp_path, skip=("record.json",), known=known)

    def sha(data: bytes) -> str:
        return hashlib.sha256(data).hexdigest()

    assert got == {
        "info.json": {"bytes": 2, "sha256": sha(b"{}")},
        "videos/a.mp4": {"bytes": 10, "sha256": "recorded-a"},
        "videos/b.mp4": {"bytes": 12, "sha256": sha(b"b" * 12)},
    }
    assert file_digests(tmp_path, skip=("record.json",))["videos/a.mp4"]["sha256"] == sha(b"a" * 10)
