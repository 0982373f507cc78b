"""Issue 25, export: hostile folders, tampered inputs and exports, and faults, each compared with a clean run.

Items: 3 (the user's files in the name folder), 4 (read-only links, --videos copy, --check of linked
media), 5a (NaN marked valid), 8b (a media link out of the workspace), 15 (sizes the encoder cannot
take), 16a (--fps 0), 22 (--check misses no edit), 23 (umask), 24 (two exports, one folder).
"""

import hashlib
import json
import os
import shutil
import stat
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from activescale.cli import main as cli
from core.storage import Storage
from core.workspace import Workspace
from export.ownership import LOCK, MARKER, SHARD_RECORD, ExportLock
from samples.agibot import EpisodeSpec, write_sample_release
from tests.helpers import command, ingest

SHARDS = ["agibot-0000", "agibot-0001", "agibot-0002"]  # one episode each with --shard-frames 24


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A workspace of three AgiBot episodes and its clean export (one shard per episode)."""
    root = tmp_path_factory.mktemp("hostile_export")
    release = write_sample_release(
        root / "agibot", [EpisodeSpec(390, 100 + i, 20 + 2 * i) for i in range(3)], width=64, height=48
    )
    ws = root / "ws"
    assert ingest("agibot", release, ws, workers=1) == 0
    out = root / "clean"
    assert cli(export_args(ws, out)) == 0
    return ws, out / "mixture"


def export_args(ws, out, *more) -> list[str]:
    return [*command("export", "lerobot", workspace=ws, out=out, shard_frames=24), *more]


def files_of(folder: Path) -> dict[str, str]:
    """sha256 of every file under `folder` by relative path (hidden ones too)."""
    return {
        p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


def copy_workspace(ws: Path, dest: Path) -> Path:
    shutil.copytree(ws, dest, copy_function=shutil.copy2)
    for path in dest.rglob("*.mp4"):  # the clean export made the media read-only; a copy we may edit
        path.chmod(0o644)
    return dest


def failure_rows(folder: Path) -> list[dict]:
    return pq.read_table(folder / "failures.parquet").to_pylist()


def episode_frames(ws: Path, index: int) -> tuple[dict, Path]:
    episode = sorted(Workspace(ws).episodes().to_pylist(), key=lambda e: e["episode_id"])[index]
    return episode, ws / episode["frames_path"]


# -- 3. the user's files in the export's own name folder -----------------------------------------


@pytest.mark.parametrize(
    "rel, content",
    [
        ("failures.parquet", b"my failures"),
        (".pieces/notes.txt", b"my notes"),
        ("mixture.json", b'{"my": "mixture"}'),
    ],
    ids=["failures", "pieces", "mixture"],
)
def test_a_name_folder_holding_the_users_files_is_refused_and_left_as_it_is(clean, tmp_path, capsys, rel, content):
    ws, _ = clean
    folder = tmp_path / "out" / "mine"
    (folder / rel).parent.mkdir(parents=True)
    (folder / rel).write_bytes(content)
    (folder / "keep.txt").write_text("also mine")
    before = files_of(folder)
    assert cli([*export_args(ws, tmp_path / "out"), "--name", "mine"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and err.count("\n") == 1
    assert str(folder / rel.split("/")[0]) in err and "not an activescale export folder" in err
    assert files_of(folder) == before  # nothing deleted, overwritten or added (no marker, no lock)


def test_an_export_of_an_older_version_without_the_marker_is_still_ours(clean, tmp_path, capsys):
    ws, reference = clean
    old = tmp_path / "out" / "mixture"
    shutil.copytree(reference, old)
    (old / MARKER).unlink()  # what an export before the marker left
    assert cli(export_args(ws, tmp_path / "out")) == 0
    assert capsys.readouterr().out.count("(unchanged, kept)") == len(SHARDS)
    assert files_of(old) == files_of(reference)  # recognised, kept, and marked again


def test_a_folder_with_other_files_of_the_users_is_taken_and_they_are_kept(clean, tmp_path):
    ws, reference = clean
    folder = tmp_path / "out" / "mixture"
    folder.mkdir(parents=True)
    (folder / "notes.txt").write_text("mine")
    assert cli(export_args(ws, tmp_path / "out")) == 0
    assert (folder / "notes.txt").read_text() == "mine"
    got = files_of(folder)
    del got["notes.txt"]
    assert got == files_of(reference)


# -- 4 and 8b. linked videos are read-only; --videos copy; media links out of the workspace ------------


def test_linked_videos_are_read_only_and_check_catches_an_edit_of_the_workspace_media(clean, tmp_path, capsys):
    ws, reference = clean
    ws = copy_workspace(ws, tmp_path / "ws")
    assert cli(export_args(ws, tmp_path / "out")) == 0
    folder = tmp_path / "out" / "mixture"
    assert files_of(folder) == files_of(reference)
    video = folder / SHARDS[1] / "videos/observation.images.front/chunk-000/file-000.mp4"
    episode, _ = episode_frames(ws, 1)
    media = ws / next(c["media_path"] for c in episode["cameras"] if c["role"] == "front")
    assert os.path.samefile(video, media)  # a hard link: no bytes copied
    assert stat.S_IMODE(video.stat().st_mode) == 0o444  # so a tool cannot write through it in place
    if os.geteuid():  # root writes whatever the mode says
        with pytest.raises(PermissionError):
            video.open("r+b")
    media.chmod(0o644)
    with media.open("r+b") as f:  # an in-place edit of the workspace's file: the export's changes with it
        f.seek(media.stat().st_size // 2)
        f.write(b"\xff\xff\xff\xff")
    capsys.readouterr()
    assert cli(["export", "lerobot", "--check", str(folder)]) == 1
    out = capsys.readouterr().out
    problems = [line for line in out.splitlines() if "PROBLEM" in line]
    assert problems and all(SHARDS[1] in line for line in problems)
    assert any(
        "videos/observation.images.front/chunk-000/file-000.mp4 differs from what export wrote" in p for p in problems
    )


def test_videos_copy_gives_writable_files_of_the_same_bytes(clean, tmp_path):
    ws, reference = clean
    assert cli(export_args(ws, tmp_path / "out", "--videos", "copy")) == 0
    folder = tmp_path / "out" / "mixture"
    # they say how the shard was made: the records (its signature) and the cards (the options given)
    records = {f"{s}/{name}" for s in SHARDS for name in (SHARD_RECORD, "README.md")}
    got, want = files_of(folder), files_of(reference)
    assert {k: v for k, v in got.items() if k not in records} == {k: v for k, v in want.items() if k not in records}
    episode, _ = episode_frames(ws, 0)
    media = ws / next(c["media_path"] for c in episode["cameras"] if c["role"] == "front")
    video = folder / SHARDS[0] / "videos/observation.images.front/chunk-000/file-000.mp4"
    assert not os.path.samefile(video, media) and video.stat().st_mode & stat.S_IWUSR
    assert cli(["export", "lerobot", "--check", str(folder)]) == 0


def test_a_media_link_out_of_the_workspace_fails_its_episode_alone(clean, tmp_path, capsys):
    ws, reference = clean
    ws = copy_workspace(ws, tmp_path / "ws")
    episode, _ = episode_frames(ws, 1)
    media = ws / next(c["media_path"] for c in episode["cameras"] if c["role"] == "front")
    outside = tmp_path / "elsewhere.mp4"
    shutil.copyfile(media, outside)
    media.unlink()
    media.symlink_to(outside)
    assert cli(export_args(ws, tmp_path / "out")) == 1
    folder = tmp_path / "out" / "mixture"
    (row,) = failure_rows(folder)
    assert row["episode_id"] == episode["episode_id"] and "outside" in row["reason"] and str(outside) in row["reason"]
    assert not (folder / SHARDS[1]).exists() and not (folder / "mixture.json").exists()
    for shard in (SHARDS[0], SHARDS[2]):  # the other shards are the clean run's
        assert files_of(folder / shard) == files_of(reference / shard)


# -- 5a. a NaN marked valid in a tampered frame table -------------------------------------------------


def _nan_marked_valid(table: pa.Table, column: str, row: int, dim: int) -> pa.Table:
    values = table.column(column).combine_chunks()
    flat = values.flatten().to_numpy(zero_copy_only=False).reshape(len(values), -1).copy()
    flat[row, dim] = np.nan
    mask_name = {"state": "state_mask", "observation.state": "valid.observation.state"}[column]
    mask = table.column(mask_name).combine_chunks()
    flags = mask.flatten().to_numpy(zero_copy_only=False).reshape(len(mask), -1).copy()
    flags[row, dim] = True
    table = table.set_column(
        table.column_names.index(column),
        column,
        pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1]),
    )
    return table.set_column(
        table.column_names.index(mask_name),
        mask_name,
        pa.FixedSizeListArray.from_arrays(pa.array(flags.reshape(-1)), flags.shape[1]),
    )


def test_a_nan_marked_valid_in_a_frame_table_fails_its_episode_alone(clean, tmp_path):
    ws, reference = clean
    ws = copy_workspace(ws, tmp_path / "ws")
    episode, frames = episode_frames(ws, 2)
    pq.write_table(_nan_marked_valid(pq.read_table(frames), "state", 5, 3), frames)
    assert cli(export_args(ws, tmp_path / "out")) == 1
    folder = tmp_path / "out" / "mixture"
    (row,) = failure_rows(folder)
    assert row["episode_id"] == episode["episode_id"] and row["stage"] == "export"
    assert (
        "frame 5" in row["reason"]
        and "observation.state[3] is nan" in row["reason"]
        and "marks it valid" in row["reason"]
    )
    for shard in SHARDS[:2]:
        assert files_of(folder / shard) == files_of(reference / shard)


def test_check_flags_a_nan_marked_valid_in_an_export(clean, tmp_path, capsys):
    _, reference = clean
    folder = tmp_path / "mixture"
    shutil.copytree(reference, folder)
    data = folder / SHARDS[0] / "data/chunk-000/file-000.parquet"
    pq.write_table(_nan_marked_valid(pq.read_table(data), "observation.state", 4, 0), data)
    capsys.readouterr()
    assert cli(["export", "lerobot", "--check", str(folder)]) == 1
    out = capsys.readouterr().out
    assert f"{SHARDS[0]}: row 4: observation.state[0] is nan but valid.observation.state marks it valid" in out


# -- 15 and 16a. options the encoder or the frame grid cannot take ---------------------------------------


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--resize", "16x16"], "--resize 16x16: frames of 16x16 (WxH) are too small for the av1 encoder"),
        (["--resize", "48x24"], "frames of 24x48 (WxH) are too small"),
        (["--fps", "0"], "--fps 0: the export fps must be a positive integer"),
        (["--fps", "-5"], "--fps -5: the export fps must be a positive integer"),
    ],
    ids=["resize16", "resize-narrow", "fps0", "fps-negative"],
)
def test_options_the_encoder_cannot_take_are_one_line_and_exit_2(clean, tmp_path, capsys, flags, message):
    ws, _ = clean
    assert cli(export_args(ws, tmp_path / "out", *flags)) == 2
    err = capsys.readouterr().err
    assert err.startswith("activescale: error: ") and message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()  # refused before anything was written


def _with_tiny_jpegs(path: Path) -> None:
    """The episode's camera made of 16x16 JPEGs (SVT-AV1 dies of a divide error on them)."""
    import warnings

    import cv2
    import zarr

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        group = zarr.open_group(str(path), mode="r+")
        images = group["images.front_1"]
        tiny = cv2.imencode(".jpg", np.full((16, 16, 3), 128, np.uint8))[1].tobytes()
        images[:] = np.array([tiny] * images.shape[0], dtype=object)
        features = dict(group.attrs["features"])
        features["images.front_1"] = {**features["images.front_1"], "shape": [16, 16, 3]}
        group.attrs["features"] = features


def test_an_egoverse_episode_too_small_to_encode_fails_alone_with_one_worker(tmp_path):
    from samples.egoverse import EpisodeSpec as EgoverseSpec
    from samples.egoverse import write_sample_episode

    root = tmp_path / "egoverse"
    spec = dict(frames=40, annotations=())
    write_sample_episode(root, EgoverseSpec("2026-03-15-14-22-10-000000", width=64, height=48, **spec))
    _with_tiny_jpegs(write_sample_episode(root, EgoverseSpec("2026-03-15-14-23-10-000000", **spec)))
    ws = tmp_path / "ws"
    assert cli(["ingest", "egoverse", str(root), "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 1
    (row,) = Workspace(ws).failures().to_pylist()
    assert "2026-03-15-14-23-10" in row["episode_id"] and "too small for the av1 encoder" in row["reason"]
    (good,) = Workspace(ws).episodes().to_pylist()
    assert "2026-03-15-14-22-10" in good["episode_id"]
    alone = tmp_path / "alone"
    only = tmp_path / "only"
    write_sample_episode(only, EgoverseSpec("2026-03-15-14-22-10-000000", width=64, height=48, **spec))
    assert cli(["ingest", "egoverse", str(only), "--workspace", str(alone), "--workers", "1", "--no-progress"]) == 0
    assert files_of(ws / "media") == files_of(alone / "media")  # the good episode as a clean run gives it


# -- 22. --check misses no edit ---------------------------------------------------------------------


def _swap_rows(folder: Path) -> None:
    path = folder / SHARDS[2] / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    order = list(range(table.num_rows))
    order[3], order[7] = order[7], order[3]
    payload = [c for c in table.column_names if c not in ("index", "frame_index", "timestamp", "episode_index")]
    swapped = table.take(pa.array(order))
    for name in payload:  # the rows' payloads swap; their indices and timestamps stay in order
        table = table.set_column(table.column_names.index(name), name, swapped.column(name))
    pq.write_table(table, path)


def _edit_task(folder: Path) -> None:
    path = folder / SHARDS[1] / "meta/tasks.parquet"
    table = pq.read_table(path)
    texts = [t + " (edited)" for t in table.column("task").to_pylist()]
    pq.write_table(table.set_column(table.column_names.index("task"), "task", pa.array(texts)), path)


def _edit_json(rel: str, edit) -> callable:
    def apply(folder: Path) -> None:
        path = folder / rel
        data = json.loads(path.read_text())
        edit(data)
        path.write_text(json.dumps(data, indent=2))

    return apply


def _valid_counts(data: dict) -> None:
    counts = data["valid_count"]["observation.state"]
    counts[0] -= 1


TAMPERS = {
    "rows-swapped": (_swap_rows, f"{SHARDS[2]}: episode 0: its rows or its task text differ"),
    "task-edited": (_edit_task, f"{SHARDS[1]}: episode 0: its rows or its task text differ"),
    "valid-counts": (
        _edit_json(f"{SHARDS[0]}/meta/activescale_stats.json", _valid_counts),
        f"{SHARDS[0]}: meta/activescale_stats.json valid_count[observation.state] differs from the data's masks",
    ),
    "episode-ids": (
        _edit_json("mixture.json", lambda m: m["shards"][0].update(episode_ids=m["shards"][0]["episode_ids"] + ["x"])),
        f"shard '{SHARDS[0]}': episode_ids differs from the shard's record",
    ),
    "clips": (
        _edit_json("mixture.json", lambda m: m["shards"][1].update(clips=[[0, 5]])),
        f"shard '{SHARDS[1]}': clips differs from the shard's record",
    ),
    "group-weights": (
        _edit_json("mixture.json", lambda m: m.update(group_weights={"robot": 0.5, "human": 0.5})),
        "group_weights {'robot': 0.5, 'human': 0.5} differ from 1:1",
    ),
    "path-climbs": (
        _edit_json("mixture.json", lambda m: m["shards"][0].update(path="../outside")),
        "'../outside' must be a relative path inside",
    ),
    "path-absolute": (
        _edit_json("mixture.json", lambda m: m["shards"][0].update(path="/tmp")),
        "'/tmp' must be a relative path inside",
    ),
}


@pytest.mark.parametrize("tamper", list(TAMPERS), ids=list(TAMPERS))
def test_check_catches_every_edit(clean, tmp_path, capsys, tamper):
    _, reference = clean
    folder = tmp_path / "mixture"
    shutil.copytree(reference, folder)
    edit, message = TAMPERS[tamper]
    edit(folder)
    capsys.readouterr()
    assert cli(["export", "lerobot", "--check", str(folder)]) == 1
    out = capsys.readouterr().out
    assert message in out, out
    if tamper.startswith(("episode", "clips", "group", "path")):  # the manifest's own digest says so too
        assert "mixture.json: differs from what export wrote" in out


def test_episode_ids_reversed_in_a_shard_of_several_episodes_is_caught(clean, tmp_path, capsys):
    ws, _ = clean
    assert cli(["export", "lerobot", "--workspace", str(ws), "--out", str(tmp_path), "--no-progress"]) == 0
    folder = tmp_path / "mixture"
    assert cli(["export", "lerobot", "--check", str(folder)]) == 0
    _edit_json("mixture.json", lambda m: m["shards"][0]["episode_ids"].reverse())(folder)
    capsys.readouterr()
    assert cli(["export", "lerobot", "--check", str(folder)]) == 1
    assert "shard 'agibot-0000': episode_ids differs from the shard's record" in capsys.readouterr().out


# -- 23 and 24. folder modes; two exports of one folder ---------------------------------------------------


def test_export_and_workspace_folders_follow_the_umask(clean, tmp_path):
    ws, _ = clean
    release = tmp_path / "agibot"
    write_sample_release(release, [EpisodeSpec(390, 100, 20)], width=64, height=48)
    previous = os.umask(0o027)
    try:
        assert ingest("agibot", release, tmp_path / "ws", workers=1) == 0
        assert cli(export_args(tmp_path / "ws", tmp_path / "out")) == 0
    finally:
        os.umask(previous)
    media = [p for p in (tmp_path / "ws" / "media").rglob("*") if p.is_dir()]
    shards = [p for p in (tmp_path / "out" / "mixture").rglob("*") if p.is_dir()]
    assert media and shards
    assert {stat.S_IMODE(p.stat().st_mode) for p in media + shards} == {0o750}


def test_a_second_export_of_the_same_folder_says_another_is_writing_there(clean, tmp_path, capsys):
    ws, reference = clean
    folder = tmp_path / "out" / "mixture"
    folder.mkdir(parents=True)
    holder = ExportLock(Storage.at(str(folder))).acquire()  # an export in flight
    try:
        assert cli(export_args(ws, tmp_path / "out")) == 2
    finally:
        holder.release()
    err = capsys.readouterr().err
    assert f"activescale: error: {folder}: another export is writing there (process {os.getpid()})" in err
    assert not (folder / "mixture.json").exists()
    assert cli(export_args(ws, tmp_path / "out")) == 0
    assert files_of(folder) == files_of(reference) and not (folder / LOCK).exists()
