"""Hostile `view` input (issue 25): `--save` onto a FIFO, a device or the workspace's own files,
`--serve` on a port in use, an export whose templates or links lead outside it, text with terminal
escapes, and a read-only workspace. Each asserts the exit code, the message, and that nothing else
changed."""

import hashlib
import json
import os
import shutil
import socket
import stat

import pytest

from activescale.cli import main as cli
from core.workspace import Workspace
from samples.egoverse import EpisodeSpec, write_sample_episode
from tests.readonly import read_only

EPISODE = "egoverse/2026-03-15-14-22-00-000000"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """One short EgoVerse episode, ingested and exported (stream copy)."""
    root = tmp_path_factory.mktemp("hostile-view")
    spec = EpisodeSpec(EPISODE.split("/")[1], frames=40, width=64, height=48, annotations=(("fold", 0, 20),))
    write_sample_episode(root / "egoverse", spec)
    ws = root / "ws"
    common = ["--workspace", str(ws), "--no-progress"]
    assert cli(["ingest", "egoverse", str(root / "egoverse"), "--workers", "1", *common]) == 0
    assert cli(["export", "lerobot", *common, "--out", str(root / "export"), "--name", "mix"]) == 0
    return Workspace(ws), root / "export" / "mix"


def _digest(root) -> dict[str, str]:
    out = {}
    for folder, _, files in os.walk(root):
        for name in files:
            path = os.path.join(folder, name)
            if not os.path.islink(path):
                with open(path, "rb") as handle:
                    out[os.path.relpath(path, root)] = hashlib.sha256(handle.read()).hexdigest()
    return out


def _view(ws: Workspace, *args: str) -> int:
    return cli(["view", EPISODE, "--workspace", str(ws.root), *args])


# -- 25. --save writes regular files only ------------------------------------------------------------


def test_save_onto_a_fifo_device_or_folder_is_refused(data, tmp_path, capsys):
    ws, _ = data
    fifo = tmp_path / "pipe.rrd"
    os.mkfifo(fifo)
    folder = tmp_path / "views"
    folder.mkdir()
    cases = [(fifo, "a FIFO (named pipe)"), (folder, "a folder")]
    if os.path.exists("/dev/full"):
        cases.append(("/dev/full", "a character device"))
    before = _digest(ws.root)
    for path, kind in cases:
        assert _view(ws, "--save", str(path)) == 2
        assert capsys.readouterr().err == (
            f"activescale: error: --save {path}: {kind}, not a regular file; give the path of a file to write\n"
        )
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode) and os.listdir(folder) == []
    assert not os.path.exists("/dev/full") or stat.S_ISCHR(os.stat("/dev/full").st_mode)
    assert _digest(ws.root) == before
    # a regular file is replaced by the recording, as before
    mine = tmp_path / "old.rrd"
    mine.write_bytes(b"old")
    assert _view(ws, "--save", str(mine)) == 0
    assert mine.stat().st_size > 1000 and not list(tmp_path.glob(".*.tmp"))


# -- 26. never into the workspace (or the export) viewed; --serve checks its port first ---------------


def test_save_into_the_workspace_or_export_is_refused(data, capsys):
    ws, export = data
    before, exported = _digest(ws.root), _digest(export)
    for target in (ws.root / "catalog" / "episodes.parquet", ws.root / "frames" / "new.rrd"):
        assert _view(ws, "--save", str(target)) == 2
        assert capsys.readouterr().err == (
            f"activescale: error: --save {target}: inside the workspace {ws.root.resolve()}; "
            "its files are not overwritten: write elsewhere\n"
        )
    target = export / "egoverse-0000" / "meta" / "info.json"
    assert cli(["view", "--export", str(export / "egoverse-0000"), "--episode", "0", "--save", str(target)]) == 2
    assert f"--save {target}: inside the export {export.resolve()}" in capsys.readouterr().err
    assert _digest(ws.root) == before and _digest(export) == exported


def test_serve_on_a_port_in_use_fails_before_writing_or_announcing(data, capsys):
    ws, _ = data
    default = ws.root.parent / "views" / "egoverse" / f"{EPISODE.split('/')[1]}.rrd"
    default.unlink(missing_ok=True)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert _view(ws, "--serve", "--port", str(port)) == 2
    out, err = capsys.readouterr()
    assert out == ""
    assert err == f"activescale: error: --port {port} on 127.0.0.1 is in use: choose another with --port N\n"
    assert not default.exists()
    assert _view(ws, "--serve", "--port", "70000") == 2
    assert "--port 70000: a TCP port is 1..65535" in capsys.readouterr().err


# -- 22 (view). an export's own paths stay inside it ---------------------------------------------------


@pytest.fixture
def shard(data, tmp_path):
    """A copy of the exported shard, to tamper with, and a file outside it."""
    _, export = data
    mix = tmp_path / "mix"
    shutil.copytree(export, mix, symlinks=True)
    outside = tmp_path / "outside"
    outside.mkdir()
    shutil.copy(next((mix / "egoverse-0000" / "data").rglob("*.parquet")), outside / "file-000.parquet")
    return mix, outside


def _edit_info(shard_root, **changes) -> None:
    path = shard_root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info.update(changes)
    path.write_text(json.dumps(info))


@pytest.mark.parametrize(
    "data_path, message",
    [
        ("../../outside/file-{file_index:03d}.parquet", "must be a relative path inside"),
        ("/etc/{chunk_index}", "must be a relative path inside"),
        ("data/{chunk_index.__class__.__mro__}", "has field {chunk_index.__class__.__mro__}"),
        ("data/{file_index:0400000000d}", "formats file_index as '0400000000d'"),
        ("data/{episode_index}.parquet", "has field {episode_index}"),
        ("data/{chunk_index!r}", "has field {chunk_index!r}"),
    ],
)
def test_exported_templates_that_leave_the_shard_are_refused(shard, tmp_path, capsys, data_path, message):
    mix, _ = shard
    _edit_info(mix / "egoverse-0000", data_path=data_path)
    before = _digest(mix)
    out = tmp_path / "v.rrd"
    assert cli(["view", "--export", str(mix), "--shard", "egoverse-0000", "--episode", "0", "--save", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and message in err and "meta/info.json data_path" in err
    assert err.count("\n") == 1 and not out.exists() and _digest(mix) == before


def test_links_out_of_the_export_are_refused(shard, tmp_path, capsys):
    mix, outside = shard
    out = tmp_path / "v.rrd"
    # a shard folder that is a link to a shard elsewhere
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(mix / "egoverse-0000", elsewhere)
    (mix / "linked-0000").symlink_to(elsewhere, target_is_directory=True)
    assert cli(["view", "--export", str(mix), "--shard", "linked-0000", "--episode", "0", "--save", str(out)]) == 2
    assert f"resolves to {elsewhere}, outside {mix.resolve()}" in capsys.readouterr().err
    assert cli(["view", "--list", "--export", str(mix)]) == 0
    assert "linked-0000" not in capsys.readouterr().out  # not listed either
    # a video that is a link to a file outside the shard
    (video,) = (mix / "egoverse-0000" / "videos").rglob("file-000.mp4")
    shutil.copy(video, outside / "front.mp4")
    video.unlink()
    video.symlink_to(outside / "front.mp4")
    assert cli(["view", "--export", str(mix), "--shard", "egoverse-0000", "--episode", "0", "--save", str(out)]) == 2
    err = capsys.readouterr().err
    assert "meta/info.json video_path" in err and f"outside {(mix / 'egoverse-0000').resolve()}" in err
    assert not out.exists()
    # the manifest's shard paths are never followed: the shard is the folder named by --shard
    video.unlink()
    shutil.copy(outside / "front.mp4", video)
    manifest = json.loads((mix / "mixture.json").read_text())
    for entry in manifest["shards"]:
        entry["path"] = str(outside)
    (mix / "mixture.json").write_text(json.dumps(manifest))
    assert cli(["view", "--export", str(mix), "--shard", "egoverse-0000", "--episode", "0", "--save", str(out)]) == 0
    assert f"recording {EPISODE}, 40 frames" in capsys.readouterr().out


# -- 10. text from the data is printed escaped ------------------------------------------------------


def test_recording_ids_and_error_messages_from_data_are_escaped(shard, tmp_path, capsys):
    mix, _ = shard
    record = mix / "egoverse-0000" / "meta" / "activescale_shard.json"
    data = json.loads(record.read_text())
    data["shard"]["episode_ids"] = ["egoverse/\x1b]0;owned\x07\x1b[2Jclear"]
    record.write_text(json.dumps(data))
    out = tmp_path / "v.rrd"
    assert cli(["view", "--export", str(mix), "--shard", "egoverse-0000", "--episode", "0", "--save", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "\x1b" not in printed and "\x07" not in printed
    assert "recording egoverse/\\x1b]0;owned\\x07\\x1b[2Jclear, 40 frames" in printed
    # an error that quotes input data: the one-line printer escapes it
    _edit_info(mix / "egoverse-0000", data_path="data/{\x1b]0;red\x07}")
    assert cli(["view", "--export", str(mix), "--shard", "egoverse-0000", "--episode", "0", "--save", str(out)]) == 2
    err = capsys.readouterr().err
    assert "\x1b" not in err and "has field {\\x1b]0;red\\x07}" in err


# -- 14. a read-only workspace can be viewed --------------------------------------------------------


def test_view_of_a_read_only_workspace(data, tmp_path, capsys):
    ws, _ = data
    before = _digest(ws.root)
    out = tmp_path / "ro.rrd"
    with read_only(ws.root):
        assert cli(["view", "--list", "--workspace", str(ws.root)]) == 0
        assert EPISODE in capsys.readouterr().out
        assert _view(ws, "--save", str(out)) == 0
    assert f"wrote {out}" in capsys.readouterr().out and out.stat().st_size > 1000
    assert _digest(ws.root) == before
