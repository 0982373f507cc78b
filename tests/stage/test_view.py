"""`activescale view`: the .rrd it writes, opened headlessly with rerun's own reader and `rerun rrd verify`."""

import json
import os
import socket
import subprocess
import sys
import time
from fractions import Fraction

import av
import numpy as np
import pyarrow.parquet as pq
import pytest
import rerun as rr
from rerun.chunk import RrdReader

import schemas
from activescale.cli import main as cli
from core.workspace import Workspace
from samples.amp import SampleSpec, bag_path_for, write_sample_bag
from samples.egoverse import EpisodeSpec as EgoverseSpec
from samples.egoverse import write_sample_episode as write_egoverse
from tests.helpers import export_lerobot
from transforms.window import WindowSpec, gather_windows, window_index
from viewer import serve_command
from viewer.recording import GRIPPER_WIDTH, series_path

HUMAN = "egoverse/2026-03-15-14-22-10-000000"
HUMAN_2 = "egoverse/2026-03-15-14-40-00-000000"


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    """One AMP bag (three cameras, grippers, base) and two EgoVerse episodes (front camera only, hands
    lost for a few frames), ingested and exported twice: per-episode videos and shared (concatenated) ones."""
    root = tmp_path_factory.mktemp("view")
    write_sample_bag(
        bag_path_for(root / "bags", "v0", "ros1"), "ros1", SampleSpec(duration_s=2.0, width=64, height=48, seed=0)
    )
    spans = (("reach for the shirt", 5, 40), ("fold it", 40, 80))
    for episode, frames in ((HUMAN, 80), (HUMAN_2, 64)):
        write_egoverse(
            root / "egoverse",
            EgoverseSpec(
                episode.split("/")[1], frames=frames, width=64, height=48, annotations=spans[: 2 if frames == 80 else 1]
            ),
        )
    ws = root / "ws"
    common = ["--workspace", str(ws), "--workers", "1", "--no-progress"]
    assert cli(["ingest", "amp", str(root / "bags"), "--codec", "h264", "--task", "open the drawer", *common]) == 0
    assert cli(["ingest", "egoverse", str(root / "egoverse"), *common]) == 0
    export = root / "export"
    assert export_lerobot(ws, export, name="mix") == 0
    assert export_lerobot(ws, export, name="shared", concat_videos=True) == 0
    assert export_lerobot(ws, export, name="v21", format="v2.1") == 0
    return Workspace(ws), export


@pytest.fixture(autouse=True)
def strict_rerun():
    """API misuse raises instead of warning, so a test cannot pass on a half-logged recording."""
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)


def _env() -> dict:
    return {**os.environ, "CI": "1"}  # the rerun CLI skips analytics when CI is set


def verify(path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "rerun", "rrd", "verify", str(path)],
        capture_output=True,
        text=True,
        env=_env(),
        timeout=60,
    )
    assert done.returncode == 0, done.stderr


class Recording:
    """Chunks of the one recording in an .rrd, by entity path (leading '/' dropped)."""

    def __init__(self, path) -> None:
        reader = RrdReader(path)
        (self.entry,) = reader.recordings()
        self.blueprints = reader.blueprints()
        self.chunks: dict[str, list] = {}
        for chunk in reader.store(store=self.entry).stream().to_chunks():
            self.chunks.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk)
        self.views: list[tuple[str, str, str]] = []  # (kind, origin, name) of every blueprint view
        for store in self.blueprints:
            for chunk in reader.store(store=store).stream().to_chunks():
                row = {k: v[0] for k, v in chunk.to_record_batch().to_pydict().items() if v and v[0] is not None}
                if "ViewBlueprint:class_identifier" in row:
                    self.views.append(
                        tuple(
                            row[f"ViewBlueprint:{k}"][0] for k in ("class_identifier", "space_origin", "display_name")
                        )
                    )

    @property
    def entities(self) -> set[str]:
        return set(self.chunks)

    def static(self, entity: str, column: str):
        for chunk in self.chunks[entity]:
            batch = chunk.to_record_batch()
            if chunk.is_static and column in batch.schema.names:
                return batch.column(column).to_pylist()[0]
        raise KeyError(f"{entity}: no static {column}")

    def temporal(self, entity: str, column: str, timeline: str = "frame") -> tuple[np.ndarray, list]:
        """(timeline values, one value per row) of every temporal row holding `column`, in timeline order."""
        keys, values = [], []
        for chunk in self.chunks.get(entity, []):
            batch = chunk.to_record_batch()
            if chunk.is_static or column not in batch.schema.names:
                continue
            keys.append(batch.column(timeline).cast("int64").to_numpy())
            values += batch.column(column).to_pylist()
        if not keys:
            return np.zeros(0, dtype=np.int64), []
        key = np.concatenate(keys)
        order = np.argsort(key, kind="stable")
        return key[order], [values[i] for i in order]


def frame_table(ws: Workspace, episode_id: str) -> tuple[dict, dict]:
    ep = next(e for e in ws.episodes().to_pylist() if e["episode_id"] == episode_id)
    table = pq.read_table(ws.path(ep["frames_path"]))
    cols = {name: np.asarray(table.column(name).to_pylist()) for name in table.column_names if name != "episode_id"}
    return ep, cols


def mp4_pts_ns(path) -> np.ndarray:
    """Presentation timestamps read with PyAV: an independent check of rerun's own reading."""
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        pts = sorted(p.pts for p in container.demux(stream) if p.size and p.pts is not None)
        tb = Fraction(stream.time_base)
    return np.array([round(p * tb * 1_000_000_000) for p in pts], dtype=np.int64)


def test_robot_episode_cameras_poses_series_and_blueprint(data, tmp_path):
    ws, _ = data
    out = tmp_path / "amp.rrd"
    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--save", str(out)]) == 0
    verify(out)
    rec = Recording(out)
    assert (rec.entry.application_id, rec.entry.recording_id) == ("activescale", "amp/v0")
    assert len(rec.blueprints) == 1
    # The layout it opens on: the 3D world, every camera, a plot per group of the 23-D vector + base, text.
    views = {(kind, origin) for kind, origin, _ in rec.views}
    assert {
        ("3D", "world"),
        ("2D", "world/cameras/front"),
        ("2D", "cameras/left_wrist"),
        ("2D", "cameras/right_wrist"),
        ("TextLog", "text"),
    } <= views
    assert sorted(name for kind, _, name in rec.views if kind == "TimeSeries") == [
        "base (v, ω)",
        "camera",
        "grippers",
        "left end effector",
        "right end effector",
    ]
    ep, cols = frame_table(ws, "amp/v0")
    n = ep["frame_count"]

    series = {series_path(kind, name) for kind in ("state", "action") for name in schemas.STATE_NAMES}
    expected = {
        "world/cameras/front", "world/cameras/front/video", "cameras/left_wrist/video", "cameras/right_wrist/video",
        "world/left_ee", "world/right_ee", "world/left_ee/gripper", "world/right_ee/gripper",
        "world/trajectories/left_ee", "world/trajectories/right_ee", "world/trajectories/camera",
        "plots/base_velocity/v", "plots/base_velocity/omega", "episode", *series,
    }  # fmt: skip
    assert expected <= rec.entities
    assert not {e for e in rec.entities if e.startswith("window")}

    # Both timelines carry every frame, with the frame table's own timestamps.
    frames, _ = rec.temporal("world/cameras/front/video", "VideoFrameReference:timestamp")
    times, _ = rec.temporal("world/cameras/front/video", "VideoFrameReference:timestamp", timeline="time")
    np.testing.assert_array_equal(frames, np.arange(n))
    np.testing.assert_array_equal(times, cols["timestamp"])
    for role in ("left_wrist", "right_wrist"):
        assert len(rec.temporal(f"cameras/{role}/video", "VideoFrameReference:timestamp")[0]) == n

    # Video frame k of the table → the mp4's own pts of <role>.video_frame[k].
    for cam in ep["cameras"]:
        entity = ("world/cameras" if cam["role"] == "front" else "cameras") + f"/{cam['role']}/video"
        _, refs = rec.temporal(entity, "VideoFrameReference:timestamp")
        want = mp4_pts_ns(ws.path(cam["media_path"]))[cols[f"{cam['role']}.video_frame"]]
        np.testing.assert_array_equal(np.array(refs).ravel(), want)
        assert rec.static(entity, "AssetVideo:blob")  # the file itself, not decoded images
        assert not {e for e in rec.entities if e.startswith(entity) and e != entity}

    # The front camera: pinhole with the catalog intrinsics (rerun stores 3x3 column-major).
    front = next(c for c in ep["cameras"] if c["role"] == "front")
    k = np.array(rec.static("world/cameras/front", "Pinhole:image_from_camera")).reshape(3, 3).T
    np.testing.assert_allclose(k, [[front["fx"], 0, front["cx"]], [0, front["fy"], front["cy"]], [0, 0, 1]], rtol=1e-6)
    assert rec.static("world/cameras/front", "Pinhole:resolution") == [[front["width"], front["height"]]]
    frames, translation = rec.temporal("world/cameras/front", "Transform3D:translation")
    np.testing.assert_array_equal(frames, np.flatnonzero(cols["camera_pose_valid"]))
    np.testing.assert_allclose(np.array(translation)[:, 0], cols["camera_pose"][frames, :3], atol=1e-6)

    # A sample pose equals the frame table's (xyzw kept as is).
    t = n // 2
    frames, translation = rec.temporal("world/left_ee", "Transform3D:translation")
    _, quaternion = rec.temporal("world/left_ee", "Transform3D:quaternion")
    np.testing.assert_allclose(translation[t][0], cols["state"][t, 0:3], atol=1e-6)
    np.testing.assert_allclose(quaternion[t][0], cols["state"][t, 3:7], atol=1e-6)
    _, right = rec.temporal("world/right_ee", "Transform3D:quaternion")
    np.testing.assert_allclose(right[t][0], cols["state"][t, 10:14], atol=1e-6)

    # Gripper fingers spread by the opening; series carry the named 23-D values.
    _, strips = rec.temporal("world/left_ee/gripper", "LineStrips3D:strips")
    (finger,) = strips[t]
    assert finger[1][1] - finger[2][1] == pytest.approx(
        GRIPPER_WIDTH * cols["state"][t, schemas.LEFT_GRIPPER], abs=1e-6
    )
    for kind in ("state", "action"):
        for dim in (0, 16, schemas.RIGHT_GRIPPER):
            frames, values = rec.temporal(series_path(kind, schemas.STATE_NAMES[dim]), "Scalars:scalars")
            np.testing.assert_array_equal(frames, np.flatnonzero(cols[f"{kind}_mask"][:, dim]))
            np.testing.assert_allclose(np.array(values).ravel(), cols[kind][frames, dim], atol=1e-6)
    frames, omega = rec.temporal("plots/base_velocity/omega", "Scalars:scalars")
    np.testing.assert_allclose(np.array(omega).ravel(), cols["base_velocity"][frames, 1], atol=1e-6)
    assert rec.temporal("text/task", "TextLog:text")[1] == [["task: open the drawer"]]


def test_human_episode_draws_no_masked_value(data, tmp_path):
    ws, _ = data
    out = tmp_path / "human.rrd"
    assert cli(["view", HUMAN, "--workspace", str(ws.root), "--save", str(out)]) == 0
    verify(out)
    rec = Recording(out)
    ep, cols = frame_table(ws, HUMAN)
    n = ep["frame_count"]
    assert rec.entry.recording_id == HUMAN
    # One camera (front), no grippers, no base: nothing logged for what the source does not have.
    assert {e for e in rec.entities if "cameras" in e} == {"world/cameras/front", "world/cameras/front/video"}
    assert not {e for e in rec.entities if "gripper" in e or "base_velocity" in e}

    left_valid = cols["state_mask"][:, schemas.LEFT_EE_SLICE].all(axis=1)
    assert 0 < left_valid.sum() < n  # the sample loses the left hand for a while
    frames, translation = rec.temporal("world/left_ee", "Transform3D:translation")
    np.testing.assert_array_equal(frames, np.flatnonzero(left_valid))
    np.testing.assert_allclose(np.array(translation)[:, 0], cols["state"][frames, :3], atol=1e-6)
    frames, axes = rec.temporal("world/left_ee", "TransformAxes3D:axis_length")
    np.testing.assert_array_equal(frames, np.arange(n))
    assert (np.array(axes).ravel() > 0).tolist() == left_valid.tolist()  # hidden while masked
    frames, values = rec.temporal(series_path("state", "left_ee.x"), "Scalars:scalars")
    np.testing.assert_array_equal(frames, np.flatnonzero(cols["state_mask"][:, 0]))
    assert np.isfinite(np.array(values, dtype=float)).all()
    # The trajectory is broken at the gap instead of drawn across it.
    strips = rec.static("world/trajectories/left_ee", "LineStrips3D:strips")
    assert len(strips) == 2 and sum(len(s) for s in strips) == left_valid.sum()

    frames, texts = rec.temporal("text/subtasks", "TextLog:text")
    assert frames.tolist() == [s["start"] for s in ep["subtasks"]]
    assert [t[0] for t in texts] == [
        f"subtask {i + 1}/2: {s['text']} (frames {s['start']}–{s['end'] - 1})" for i, s in enumerate(ep["subtasks"])
    ]


def test_exported_human_episode_with_its_training_window(data, tmp_path):
    ws, export = data
    t = 60
    out = tmp_path / "window.rrd"
    assert (
        cli(
            [
                "view",
                "--export",
                str(export / "mix"),
                "--shard",
                "egoverse-0000",
                "--episode",
                "0",
                "--window",
                str(t),
                "--save",
                str(out),
            ]
        )
        == 0
    )
    verify(out)
    rec = Recording(out)
    assert rec.entry.recording_id == HUMAN
    ep, cols = frame_table(ws, HUMAN)
    n = ep["frame_count"]
    frames, _ = rec.temporal("world/cameras/front/video", "VideoFrameReference:timestamp")
    np.testing.assert_array_equal(frames, np.arange(n))
    # The export keeps fov, not intrinsics: the pinhole comes back from fov_x / fov_y.
    front = ep["cameras"][0]
    k = np.array(rec.static("world/cameras/front", "Pinhole:image_from_camera")).reshape(3, 3).T
    np.testing.assert_allclose([k[0, 0], k[1, 1]], [front["fx"], front["fy"]], rtol=1e-4)

    # The window as the trainer builds it (mixture.json's spec), from the workspace frame table.
    manifest = json.loads((export / "mix" / "mixture.json").read_text())
    spec = WindowSpec(tuple(manifest["window"]["history_offsets"]), manifest["window"]["chunk_length"])
    args = [cols[c] for c in ("state", "state_mask", "action", "action_mask", "camera_pose", "camera_pose_valid")]
    want = gather_windows(*args, spec, reanchor=True, starts=[t])
    index = window_index(n, spec, cols["camera_pose_valid"], starts=[t])
    pts = mp4_pts_ns(export / "mix" / "egoverse-0000/videos/observation.images.front/chunk-000/file-000.mp4")
    for i, offset in enumerate(spec.history_offsets):
        entity = "window/history/" + ("t" if offset == 0 else f"t{offset}")
        assert bool(want.camera_history_valid[0, i]) == (entity in rec.entities)
        np.testing.assert_allclose(
            rec.static(entity, "Transform3D:translation")[0], want.camera_history[0, i, :3], atol=1e-5
        )
        assert rec.static(f"{entity}/video", "VideoFrameReference:timestamp") == pts[index.history[0, i]]
    # Re-anchored: the anchor (earliest history frame, t-48) is the origin of the window's frame.
    np.testing.assert_allclose(rec.static("window/anchor", "Transform3D:translation")[0], [0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(
        np.abs(rec.static("window/anchor", "Transform3D:quaternion")[0]), [0, 0, 0, 1], atol=1e-6
    )
    assert rec.static("window", "ViewCoordinates:xyz") == [[3, 2, 5]]  # RDF: the anchor camera's optical frame
    frames, values = rec.temporal("window/" + series_path("action", "left_ee.x"), "Scalars:scalars")
    steps = np.flatnonzero(want.action_mask[0, :, 0])
    np.testing.assert_array_equal(frames, t + steps)  # the chunk on the episode's own frames, padding dropped
    np.testing.assert_allclose(np.array(values).ravel(), want.action[0, steps, 0], atol=1e-5)
    assert len(frames) <= n - t
    positions = rec.static("window/action_chunk/right_ee", "Points3D:positions")
    right = want.action_mask[0][:, schemas.RIGHT_EE_SLICE].all(axis=1)
    np.testing.assert_allclose(positions, want.action[0][right][:, 7:10], atol=1e-5)


def test_robot_window_stays_in_the_robot_frame(data, tmp_path):
    ws, _ = data
    t = 30
    out = tmp_path / "robot-window.rrd"
    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--window", str(t), "--save", str(out)]) == 0
    rec = Recording(out)
    _, cols = frame_table(ws, "amp/v0")
    np.testing.assert_allclose(
        rec.static("window/state/left_ee", "Transform3D:translation")[0], cols["state"][t, :3], atol=1e-6
    )
    np.testing.assert_allclose(
        rec.static("window/history/t-16", "Transform3D:translation")[0], cols["camera_pose"][t - 16, :3], atol=1e-6
    )
    assert "window/history/t-48" not in rec.entities  # before the episode: padding, not drawn
    np.testing.assert_allclose(
        rec.static("window/anchor", "Transform3D:translation")[0], cols["camera_pose"][t - 16, :3], atol=1e-6
    )
    frames, values = rec.temporal("window/" + series_path("action", "left_gripper.opening"), "Scalars:scalars")
    np.testing.assert_array_equal(frames, np.arange(t, len(cols["state"])))
    np.testing.assert_allclose(np.array(values).ravel(), cols["action"][t:, schemas.LEFT_GRIPPER], atol=1e-6)


def test_lost_camera_pose_hides_the_frustum_and_a_short_video_is_refused(data, tmp_path):
    from dataclasses import replace

    from viewer import ViewError, load_workspace_episode, write_recording

    ws, _ = data
    episode = load_workspace_episode(ws, HUMAN)
    episode.camera_pose_valid[10:20] = False
    rec = Recording(write_recording(episode, tmp_path / "lost.rrd"))
    frames, colors = rec.temporal("world/cameras/front", "Pinhole:color")
    np.testing.assert_array_equal(frames, np.arange(episode.frames))
    alpha = np.array(colors).ravel() & 0xFF  # rerun packs RGBA as 0xRRGGBBAA
    assert (alpha == 0).tolist() == (~episode.camera_pose_valid).tolist()
    with pytest.raises(KeyError):
        rec.static("world/cameras/front", "Pinhole:color")  # a static colour would override the per-frame one
    frames, _ = rec.temporal("world/cameras/front", "Transform3D:translation")
    np.testing.assert_array_equal(frames, np.flatnonzero(episode.camera_pose_valid))

    front = episode.cameras[0]
    episode.cameras[0] = replace(front, video_frame=front.video_frame + 5)
    with pytest.raises(ViewError, match="video and frame table disagree"):
        write_recording(episode, tmp_path / "short.rrd")
    assert not list(tmp_path.glob("*short.rrd*"))  # no half-written file left behind


def test_shared_export_video_is_addressed_from_the_episode_start(data, tmp_path):
    ws, export = data
    shard = export / "shared" / "egoverse-0000"
    meta = pq.read_table(shard / "meta/episodes/chunk-000/file-000.parquet").to_pylist()[1]
    key = "observation.images.front"
    assert meta[f"videos/{key}/from_timestamp"] > 0  # both episodes in one file
    out = tmp_path / "shared.rrd"
    assert cli(["view", "--export", str(shard), "--episode", "1", "--save", str(out)]) == 0
    verify(out)
    rec = Recording(out)
    assert rec.entry.recording_id == HUMAN_2
    pts = mp4_pts_ns(shard / f"videos/{key}/chunk-000/file-{meta[f'videos/{key}/file_index']:03d}.mp4")
    first = int(np.searchsorted(pts, round(meta[f"videos/{key}/from_timestamp"] * 1e9) - 1_000_000))
    assert first == 80  # after episode 0's frames
    frames, refs = rec.temporal("world/cameras/front/video", "VideoFrameReference:timestamp")
    np.testing.assert_array_equal(frames, np.arange(meta["length"]))
    np.testing.assert_array_equal(np.array(refs).ravel(), pts[first : first + meta["length"]])
    _, cols = frame_table(ws, HUMAN_2)
    _, translation = rec.temporal("world/cameras/front", "Transform3D:translation")
    np.testing.assert_allclose(translation[7][0], cols["camera_pose"][7, :3], atol=1e-6)


def test_a_v21_export_lists_and_views_as_its_v30_twin(data, tmp_path, capsys):
    """`--format v2.1`: meta/episodes.jsonl, a parquet and an mp4 per episode, subtasks.jsonl."""
    ws, export = data
    assert cli(["view", "--list", "--export", str(export / "v21")]) == 0
    listed = capsys.readouterr().out
    assert "shard egoverse-0000 (human): 2 episode(s)" in listed
    assert f"--shard egoverse-0000 --episode 1  {HUMAN_2}  64 frames" in listed
    recordings = {}
    for name in ("mix", "v21"):
        out = tmp_path / f"{name}.rrd"
        target = ["--export", str(export / name), "--shard", "egoverse-0000", "--episode", "0", "--window", "50"]
        assert cli(["view", *target, "--save", str(out)]) == 0
        verify(out)
        recordings[name] = Recording(out)
    v30, v21 = recordings["mix"], recordings["v21"]
    assert v21.entry.recording_id == v30.entry.recording_id == HUMAN
    assert v21.entities == v30.entities
    pts = mp4_pts_ns(export / "v21/egoverse-0000/videos/chunk-000/observation.images.front/episode_000000.mp4")
    frames, refs = v21.temporal("world/cameras/front/video", "VideoFrameReference:timestamp")
    np.testing.assert_array_equal(np.array(refs).ravel(), pts[frames])  # the episode's own file, from 0
    checks = [
        ("world/cameras/front", "Transform3D:translation"),
        ("world/cameras/front/video", "VideoFrameReference:timestamp"),
        ("text/subtasks", "TextLog:text"),
        ("text/task", "TextLog:text"),
        ("window/" + series_path("action", "left_ee.x"), "Scalars:scalars"),
    ]
    for entity, column in checks:
        want, got = v30.temporal(entity, column), v21.temporal(entity, column)
        assert len(got[1]), (entity, column)
        np.testing.assert_array_equal(got[0], want[0])
        assert got[1] == want[1], (entity, column)
    assert any("fold it" in str(t) for t in v21.temporal("text/subtasks", "TextLog:text")[1])


def test_bulk_data_goes_through_send_columns(data, tmp_path, monkeypatch):
    """Every per-frame value is sent as columns: `log` is only called for static data, as often for an
    80-frame episode as for a 64-frame one."""
    ws, _ = data
    calls: dict[str, list[bool]] = {HUMAN: [], HUMAN_2: []}
    original = rr.RecordingStream.log

    def counting_log(self, path, *args, static=False, **kwargs):
        calls.get(self.get_recording_id(), []).append(static)  # (the blueprint's own stream is not counted)
        return original(self, path, *args, static=static, **kwargs)

    monkeypatch.setattr(rr.RecordingStream, "log", counting_log)
    for episode in calls:
        assert (
            cli(["view", episode, "--workspace", str(ws.root), "--save", str(tmp_path / "a.rrd"), "--window", "10"])
            == 0
        )
    assert calls[HUMAN] and all(calls[HUMAN]) and all(calls[HUMAN_2])
    assert len(calls[HUMAN]) == len(calls[HUMAN_2])


def test_spawn_streams_the_same_recording(data, tmp_path, monkeypatch):
    ws, _ = data
    out = tmp_path / "spawned.rrd"

    def spawn_into_file(self, **kwargs):  # no display here: the "viewer" is a file sink
        self.save(out)

    monkeypatch.setattr(rr.RecordingStream, "spawn", spawn_into_file)
    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--spawn"]) == 0
    rec = Recording(out)
    assert rec.entry.recording_id == "amp/v0" and "world/cameras/front/video" in rec.entities
    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--spawn", "--save", str(out)]) == 2


def test_default_output_beside_the_workspace_and_clear_errors(data, capsys):
    ws, export = data
    assert cli(["view", "amp/v0", "--workspace", str(ws.root)]) == 0
    written = ws.root.parent / "views" / "amp" / "v0.rrd"
    assert f"rerun {written}" in capsys.readouterr().out
    verify(written)

    assert cli(["view", "amp/v9", "--workspace", str(ws.root)]) == 2
    err = capsys.readouterr().err
    assert (
        "unknown episode 'amp/v9'" in err
        and "amp/v0" in err
        and f"activescale view --list --workspace {ws.root}" in err
    )
    assert cli(["view", "--list", "--workspace", str(ws.root)]) == 0
    listed = capsys.readouterr().out
    assert all(e in listed for e in ("amp/v0", HUMAN, HUMAN_2))
    assert cli(["view", "--list", "--export", str(export / "mix")]) == 0
    assert "--shard egoverse-0000 --episode 0" in capsys.readouterr().out

    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--window", "500"]) == 2
    assert "--window 500: the episode has frames 0..59" in capsys.readouterr().err
    assert cli(["view", "--export", str(export / "mix"), "--shard", "amp-0009", "--episode", "0"]) == 2
    assert "shards there: amp-0000, egoverse-0000" in capsys.readouterr().err
    assert cli(["view", "--export", str(export / "mix"), "--shard", "amp-0000", "--episode", "7"]) == 2
    assert "no episode 7; the shard has episodes 0..0" in capsys.readouterr().err
    assert cli(["view", "../etc", "--workspace", str(ws.root)]) == 2


@pytest.mark.skipif(not os.path.exists("/proc/net/tcp"), reason="reads listening sockets from /proc (Linux)")
def test_serve_listens_on_loopback_only(data, tmp_path):
    ws, _ = data
    out = tmp_path / "served.rrd"
    assert cli(["view", "amp/v0", "--workspace", str(ws.root), "--save", str(out)]) == 0
    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    command = serve_command(out, port)
    assert command[command.index("--bind") + 1] == "127.0.0.1"
    server = subprocess.Popen(command, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        listening = set()
        for _ in range(100):
            rows = [line.split() for line in open("/proc/net/tcp").read().splitlines()[1:]]
            listening = {r[1] for r in rows if r[3] == "0A" and int(r[1].split(":")[1], 16) == port}  # 0A = LISTEN
            if listening:
                break
            time.sleep(0.1)
        assert listening == {f"0100007F:{port:04X}"}  # 127.0.0.1, not 0.0.0.0
    finally:
        server.terminate()
        server.wait(timeout=10)
    with socket.socket() as s:  # the process we stopped was the server itself, not a wrapper around it
        assert s.connect_ex(("127.0.0.1", port)) != 0
