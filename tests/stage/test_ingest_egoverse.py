"""`activescale ingest egoverse`: Zarr v3 episodes → workspace → LeRobot, with tracking dropouts masked.

Fixtures are real Zarr v3 groups (zarr 3, VariableLengthBytes JPEG blobs, padded time axis); expected
values come from the sample's analytic poses and independent numpy formulas.
"""

import json
import logging

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
from lerobot.datasets import LeRobotDataset

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.egoverse.convert import embodiment_arms
from ingest.egoverse.errors import EmbodimentError
from samples import egoverse as S
from tests.helpers import failed, ingest, quat_matrix, rows

W, H = 96, 72
GOOD = [
    S.EpisodeSpec("2026-03-15-14-22-10-000000", width=W, height=H),
    S.EpisodeSpec(
        "2026-03-15-14-30-00-000000",
        width=W,
        height=H,
        embodiment="aria_bimanual",
        faults=("span_outside",),
        scene={"scene_desc": "home kitchen counter", "lab": "aria"},
    ),
    S.EpisodeSpec("2026-03-15-14-40-00-000000", frames=60, width=W, height=H, faults=("no_head_pose",), annotations=()),
]
BAD = {
    "2026-03-16-00-00-01-000000": (("non_unit_quaternion",), "PoseQuaternionError"),
    "2026-03-16-00-00-02-000000": (("zero_quaternion",), "PoseQuaternionError"),
    "2026-03-16-00-00-03-000000": (("total_frames_too_large",), "ZarrLayoutError"),
    "2026-03-16-00-00-04-000000": (("missing:left.obs_wrist_pose",), "ZarrLayoutError"),
    "2026-03-16-00-00-05-000000": (("corrupt_jpeg",), "ImageDecodeError"),
    # checked against the stored shapes before anything is allocated (it took 9 GB and 10 min)
    "2026-03-16-00-00-06-000000": (("declares_3m_frames",), "ZarrLayoutError"),
}


def quat_matrix_wxyz(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a wxyz quaternion (textbook formula, no scipy)."""
    return quat_matrix(q, "wxyz")


def quat_matrix_xyzw(q: np.ndarray) -> np.ndarray:
    return quat_matrix_wxyz(q[..., [3, 0, 1, 2]])


def _break_metadata(group):  # an array's zarr.json cut short (a copy interrupted mid-file)
    meta = group / "left.obs_wrist_pose" / "zarr.json"
    meta.write_bytes(meta.read_bytes()[:40])


def _flip_shard_bytes(group):  # bit rot in a shard: its crc32c index checksum no longer matches
    shard = next(p for p in (group / "right.obs_wrist_pose" / "c").rglob("*") if p.is_file())
    data = bytearray(shard.read_bytes())
    data[-5] ^= 0xFF
    shard.write_bytes(bytes(data))


def _truncate_image_chunk(group):  # one JPEG chunk cut short: zstd cannot decompress it
    chunk = group / "images.front_1" / "c" / "30"
    chunk.write_bytes(chunk.read_bytes()[:7])


# Written clean by the sample writer, then damaged on disk as zarr's own files would be.
DAMAGED = {
    "2026-03-16-00-00-07-000000": (_break_metadata, "ZarrLayoutError", "left.obs_wrist_pose/zarr.json is not valid"),
    "2026-03-16-00-00-08-000000": (_flip_shard_bytes, "ZarrDataError", "array 'right.obs_wrist_pose' frames 0..70"),
    "2026-03-16-00-00-09-000000": (_truncate_image_chunk, "ZarrDataError", "array 'images.front_1' frames 0..64"),
}


@pytest.fixture(scope="module")
def ingested(tmp_path_factory):
    root = tmp_path_factory.mktemp("egoverse")
    for spec in GOOD:
        S.write_sample_episode(root / "release", spec)
    for ep_hash, (faults, _) in BAD.items():
        S.write_sample_episode(
            root / "release", S.EpisodeSpec(ep_hash, frames=70, width=W, height=H, faults=faults, annotations=())
        )
    for ep_hash, (damage, _, _) in DAMAGED.items():
        S.write_sample_episode(root / "release", S.EpisodeSpec(ep_hash, frames=70, width=W, height=H, annotations=()))
        damage(root / "release" / f"{ep_hash}.zarr")
    ws = Workspace(root / "ws")
    return root / "release", ws, ingest("egoverse", root / "release", ws.root, workers=2)


def frames(ws, eid):
    table = pq.read_table(ws.path(rows(ws)[eid]["frames_path"]))
    return {c: np.array(table.column(c).to_pylist()) for c in table.column_names if c != "episode_id"}


def test_bad_episodes_fail_alone_with_their_error(ingested):
    _, ws, rc = ingested
    assert rc == 1
    assert set(rows(ws)) == {f"egoverse/{s.episode_hash}" for s in GOOD}
    failures = failed(ws)
    for ep_hash, (faults, error) in BAD.items():
        f = failures[f"egoverse/{ep_hash}"]
        assert f["error"] == error, (faults, f["reason"])
        assert ep_hash in f["reason"]
    assert "frame 40" in failures["egoverse/2026-03-16-00-00-01-000000"]["reason"]
    assert "holds only" in failures["egoverse/2026-03-16-00-00-03-000000"]["reason"]
    assert "frame 10" in failures["egoverse/2026-03-16-00-00-05-000000"]["reason"]


def test_damaged_zarr_files_fail_alone_naming_the_array_and_file(ingested):
    release, ws, _ = ingested
    failures = failed(ws)
    for ep_hash, (_, error, text) in DAMAGED.items():
        f = failures[f"egoverse/{ep_hash}"]
        assert (f["error"], f["input_path"]) == (error, str(release / f"{ep_hash}.zarr")), f["reason"]
        assert text in f["reason"], f["reason"]
    assert "corrupted or truncated" in failures["egoverse/2026-03-16-00-00-08-000000"]["reason"]


def test_padding_cut_to_total_frames_and_wxyz_becomes_xyzw_with_the_same_rotation(ingested):
    release, ws, _ = ingested
    spec = GOOD[0]
    eid = f"egoverse/{spec.episode_hash}"
    f = frames(ws, eid)
    n = spec.frames
    assert rows(ws)[eid]["frame_count"] == len(f["state"]) == n  # arrays on disk hold 200 rows
    k = np.arange(n)
    on_disk = S.xyz_wxyz(*S.head_pose(k))  # what the store holds: xyz + wxyz
    cam = f["state"][:, schemas.CAMERA_SLICE]
    np.testing.assert_allclose(cam[:, :3], on_disk[:, :3], atol=1e-6)
    np.testing.assert_allclose(quat_matrix_xyzw(cam[:, 3:]), quat_matrix_wxyz(on_disk[:, 3:]), atol=1e-6)
    tracked = np.ones(n, dtype=bool)
    tracked[slice(*spec.sentinel_frames)] = False
    wrist = S.xyz_wxyz(*S.hand_pose("left", "wrist", k))
    left = f["state"][:, schemas.LEFT_EE_SLICE]
    np.testing.assert_allclose(left[tracked, :3], wrist[tracked, :3], atol=1e-6)
    np.testing.assert_allclose(quat_matrix_xyzw(left[tracked, 3:]), quat_matrix_wxyz(wrist[tracked, 3:]), atol=1e-6)
    # Sign continuity on the tracked rows.
    q = cam[:, 3:]
    assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0)


def test_sentinel_and_zero_rows_are_masked_and_left_out_of_statistics(ingested, tmp_path):
    _, ws, _ = ingested
    spec = GOOD[0]
    f = frames(ws, f"egoverse/{spec.episode_hash}")
    lost_left = np.zeros(spec.frames, dtype=bool)
    lost_left[slice(*spec.sentinel_frames)] = True
    lost_right = np.zeros(spec.frames, dtype=bool)
    lost_right[slice(*spec.zero_frames)] = True
    np.testing.assert_array_equal(f["state_mask"][:, 0], ~lost_left)
    np.testing.assert_array_equal(f["state_mask"][:, 7], ~lost_right)
    assert not f["state_mask"][:, 21:].any() and not f["action_mask"][:, 21:].any()  # no human grippers
    assert np.all(np.abs(f["state"]) < 1e3)  # the 1e9 sentinel never reaches a value
    np.testing.assert_array_equal(f["egoverse.left.tracked"], ~lost_left)
    # Action = next frame's poses, masked where the next frame is lost.
    np.testing.assert_allclose(f["action"][:-1, :7][~lost_left[1:]], f["state"][1:, :7][~lost_left[1:]])
    np.testing.assert_array_equal(f["action_mask"][:-1, 0], ~lost_left[1:])
    # Export statistics count and average only the tracked rows.
    out = tmp_path / "export"
    assert (
        cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "h", "--no-progress"]) == 0
    )
    stats = json.loads((out / "h/egoverse-0000/meta/stats.json").read_text())
    states = np.concatenate([frames(ws, eid)["state"] for eid in sorted(rows(ws))])
    masks = np.concatenate([frames(ws, eid)["state_mask"] for eid in sorted(rows(ws))])
    assert stats["observation.state"]["count"] == [len(states)]  # LeRobot's count: rows
    valid = json.loads((out / "h/egoverse-0000/meta/activescale_stats.json").read_text())["valid_count"]
    assert valid["observation.state"][0] == int(masks[:, 0].sum()) < len(states)
    np.testing.assert_allclose(stats["observation.state"]["mean"][0], states[masks[:, 0], 0].mean(), atol=1e-6)
    np.testing.assert_allclose(stats["observation.state"]["min"][7], states[masks[:, 7], 7].min(), atol=1e-6)


def test_fov_from_intrinsics_and_missing_head_pose_masks_the_camera(ingested):
    _, ws, _ = ingested
    f = frames(ws, f"egoverse/{GOOD[0].episode_hash}")
    fx, fy = S.INTRINSICS[0][0], S.INTRINSICS[1][1]
    np.testing.assert_allclose(
        f["camera_pose"][0, 7:], [2 * np.arctan(H / (2 * fy)), 2 * np.arctan(W / (2 * fx))], atol=1e-6
    )
    assert f["camera_pose_valid"].all()
    front = next(c for c in rows(ws)[f"egoverse/{GOOD[0].episode_hash}"]["cameras"] if c["role"] == "front")
    assert (front["fx"], front["cx"]) == (fx, S.INTRINSICS[0][2])
    scale_like = frames(ws, f"egoverse/{GOOD[2].episode_hash}")
    assert not scale_like["camera_pose_valid"].any() and not scale_like["state_mask"][:, 14:21].any()


def test_jpegs_encoded_once_into_an_mp4_with_one_frame_per_row(ingested):
    release, ws, _ = ingested
    spec = GOOD[0]
    ep = rows(ws)[f"egoverse/{spec.episode_hash}"]
    media = ws.path(next(c["media_path"] for c in ep["cameras"] if c["role"] == "front"))
    with av.open(str(media)) as c:
        decoded = [fr.to_ndarray(format="rgb24") for fr in c.decode(video=0)]
    assert len(decoded) == spec.frames
    import cv2
    import zarr

    blob = zarr.open_group(str(release / f"{spec.episode_hash}.zarr"), mode="r")["images.front_1"][77:78][0]
    source = cv2.cvtColor(cv2.imdecode(np.frombuffer(blob, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.abs(decoded[77].astype(int) - source.astype(int)).mean() < 12  # same picture, lossy codec


def test_annotation_spans_exclusive_and_a_bad_span_is_dropped_with_a_warning(ingested, tmp_path, caplog):
    _, ws, _ = ingested
    ep = rows(ws)[f"egoverse/{GOOD[1].episode_hash}"]
    # end_idx is exclusive (the EgoVerse spec), so spans are copied as they are; "walk away" ran past the end.
    assert [(s["text"], s["start"], s["end"]) for s in ep["subtasks"]] == list(GOOD[1].annotations)
    idx = frames(ws, f"egoverse/{GOOD[1].episode_hash}")["subtask_index"]
    assert idx[35] == 0 and idx[40] == 1 and idx[89] == 1 and idx[90] == 2 and idx[-1] == 2  # first span wins overlaps
    assert ep["scene_text"] == "scene_desc: home kitchen counter; lab: aria"
    assert ep["robot_type"] == "human_bimanual" and ep["embodiment"] == "human"
    # Run that episode in-process to see the warning.
    spec = GOOD[1]
    S.write_sample_episode(tmp_path / "one", spec)
    with caplog.at_level(logging.WARNING):
        assert ingest("egoverse", tmp_path / "one", tmp_path / "ws", workers=1) == 0
    assert any("walk away" in r.getMessage() and "dropped" in r.getMessage() for r in caplog.records)


def test_both_embodiment_naming_schemes_are_human():
    assert (
        embodiment_arms("aria_bimanual")
        == embodiment_arms("human_bimanual")
        == embodiment_arms("MECKA_BIMANUAL")
        == ("left", "right")
    )
    assert embodiment_arms("human_right_arm") == embodiment_arms("aria_right_arm") == ("right",)
    with pytest.raises(EmbodimentError):
        embodiment_arms("eva_bimanual")


def test_export_loads_in_lerobot(ingested, tmp_path):
    _, ws, _ = ingested
    out = tmp_path / "export"
    assert (
        cli(["export", "lerobot", "--workspace", str(ws.root), "--out", str(out), "--name", "h", "--no-progress"]) == 0
    )
    manifest = json.loads((out / "h/mixture.json").read_text())
    assert [(s["source"], s["group"]) for s in manifest["shards"]] == [("egoverse", "human")]
    ds = LeRobotDataset("activescale/egoverse-0000", root=out / "h/egoverse-0000", video_backend="pyav")
    catalog = sorted(rows(ws).values(), key=lambda e: e["episode_id"])
    assert [int(n) for n in ds.meta.episodes["length"]] == [e["frame_count"] for e in catalog]
    assert "observation.images.left_wrist" not in ds.meta.features  # humans have only the head camera
    item = ds[25]
    assert tuple(item["observation.images.front"].shape) == (3, H, W)
    assert item["valid.observation.state"][0].item() is False  # frame 25: left hand lost (sentinel)
    assert item["task"] == "Fold the shirt on the table into a square."


def test_a_deleted_chunk_file_is_warned_about_and_its_rows_masked(tmp_path, caplog):
    spec = S.EpisodeSpec("2026-03-17-00-00-00-000000", frames=150, width=W, height=H)
    S.write_sample_episode(tmp_path / "in", spec)
    array = tmp_path / "in" / f"{spec.episode_hash}.zarr" / "left.obs_wrist_pose"
    stored = sorted(p for p in (array / "c").rglob("*") if p.is_file())
    assert stored
    for chunk in stored:  # the left wrist's chunk files (a shard holds several chunks): every row reads as zeros
        chunk.unlink()
    args = ["ingest", "egoverse", str(tmp_path / "in"), "--workspace", str(tmp_path / "ws"), "--workers", "1"]
    with caplog.at_level(logging.WARNING):
        assert cli([*args, "--no-progress"]) == 0
    messages = [r.getMessage() for r in caplog.records]
    assert any("left.obs_wrist_pose: 2 of 2 chunks are not stored" in m for m in messages), messages
    f = frames(Workspace(tmp_path / "ws"), f"egoverse/{spec.episode_hash}")
    assert not f["state_mask"][:, 0].any() and f["state_mask"][:20, 7].all()  # left masked, right still tracked
