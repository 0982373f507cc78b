"""Bag layouts as other writers leave them: rosbag2 split files without metadata.yaml, topics with
several connections, and the real bags of other projects in ../shared/real-data/.

Split and multi-connection bags are rewritten from a sample bag with rosbags' own writers, so each
must ingest to exactly the frames of the original.
"""

import shutil
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from activescale.cli import main as cli
from core.workspace import Workspace
from ingest.amp.bag import find_bags, open_bag
from samples.amp import TOPICS, SampleSpec, write_sample_bag
from tests.real_data import REAL, needs_real_data

SPEC = SampleSpec(duration_s=1.5)


def ingest(paths, ws: Workspace) -> int:
    return cli(["ingest", "amp", *map(str, paths), "--workspace", str(ws.root), "--workers", "1", "--no-progress"])


def frames(ws: Workspace, episode_id: str):
    row = {r["episode_id"]: r for r in ws.episodes().to_pylist()}[episode_id]
    return pq.read_table(ws.path(row["frames_path"])).drop_columns(["episode_id"]), row


def split_rosbag2(src: Path, out_files: list[Path], cut_fraction: float = 0.5) -> None:
    """Rewrite the rosbag2 bag `src` as len(out_files) MCAP files cut by time, as a recorder with
    --max-bag-duration writes them, then drop their metadata.yaml."""
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    with AnyReader([src], default_typestore=typestore) as reader:
        cut = reader.start_time + int((reader.end_time - reader.start_time) * cut_fraction)
        scratch = [out.parent / f".part{i}" for i, out in enumerate(out_files)]
        writers = [Ros2Writer(p, version=9, storage_plugin=StoragePlugin.MCAP) for p in scratch]
        for w in writers:
            w.open()
        conns = [
            {c.id: w.add_connection(c.topic, c.msgtype, typestore=typestore) for c in reader.connections}
            for w in writers
        ]
        for conn, stamp, raw in reader.messages():
            part = 0 if stamp < cut else 1
            writers[part].write(conns[part][conn.id], stamp, raw)
        for w in writers:
            w.close()
    for part, out in zip(scratch, out_files):
        out.parent.mkdir(parents=True, exist_ok=True)
        (next(part.glob("*.mcap"))).rename(out)
        shutil.rmtree(part)


def test_split_files_without_metadata_are_one_episode_with_the_original_frames(tmp_path):
    original = write_sample_bag(tmp_path / "original" / "recording", "ros2-mcap", SPEC)
    split = tmp_path / "split"
    # as rosbag2 names them (after the folder), and in a folder renamed since (files follow in time)
    split_rosbag2(original, [split / "recording" / "recording_0.mcap", split / "recording" / "recording_1.mcap"])
    split_rosbag2(original, [split / "copied_run" / "recording_0.mcap", split / "copied_run" / "recording_1.mcap"])
    assert find_bags([split]) == [split / "copied_run", split / "recording"]

    clean, ws = Workspace(tmp_path / "clean"), Workspace(tmp_path / "ws")
    assert ingest([original], clean) == 0
    assert ingest([split], ws) == 0
    expected, clean_row = frames(clean, "amp/recording")
    for eid in ("amp/recording", "amp/copied_run"):
        table, row = frames(ws, eid)
        assert table.equals(expected)
        assert row["frame_count"] == clean_row["frame_count"] > 30


def test_separate_recordings_named_like_splits_stay_separate(tmp_path):
    """Two recordings saved as episode_0.mcap, episode_1.mcap (far apart in time): two episodes."""
    folder = tmp_path / "runs"
    for i in range(2):
        bag = write_sample_bag(
            tmp_path / f"r{i}" / "rec", "ros2-mcap", SampleSpec(duration_s=1.5, start_ns=SPEC.start_ns + i * 60 * 10**9)
        )
        split_rosbag2(
            bag, [tmp_path / f"r{i}" / "only" / "a.mcap", tmp_path / f"r{i}" / "only" / "b.mcap"], cut_fraction=2.0
        )
        folder.mkdir(exist_ok=True)
        (tmp_path / f"r{i}" / "only" / "a.mcap").rename(folder / f"episode_{i}.mcap")
    assert find_bags([folder]) == [folder / "episode_0.mcap", folder / "episode_1.mcap"]


def test_a_topic_with_two_connections_is_read_whole(tmp_path):
    """ROS 1: two publishers on one topic are two connections; every message of both is read."""
    original = write_sample_bag(tmp_path / "original" / "two_publishers.bag", "ros1", SPEC)
    rewritten = tmp_path / "rewritten" / "two_publishers.bag"
    rewritten.parent.mkdir()
    split_topic = TOPICS["left_arm"]
    with AnyReader([original]) as reader, Ros1Writer(rewritten) as writer:

        def add(c, callerid):
            return writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data, md5sum=c.digest, callerid=callerid)

        out = {c.id: add(c, "/publisher_a") for c in reader.connections}
        second = {c.id: add(c, "/publisher_b") for c in reader.connections if c.topic == split_topic}
        counts = [0, 0]
        for i, (conn, stamp, raw) in enumerate(reader.messages()):
            target = second[conn.id] if conn.id in second and i % 2 else out[conn.id]
            if conn.topic == split_topic:
                counts[target is not out[conn.id]] += 1
            writer.write(target, stamp, raw)
    assert min(counts) > 100  # both connections carry a good share of the joint messages
    with open_bag(rewritten) as reader:
        assert len([c for c in reader.connections if c.topic == split_topic]) == 2

    clean, ws = Workspace(tmp_path / "clean"), Workspace(tmp_path / "ws")
    assert ingest([original], clean) == 0 and ingest([rewritten], ws) == 0
    assert frames(ws, "amp/two_publishers")[0].equals(frames(clean, "amp/two_publishers")[0])


@needs_real_data
def test_real_bags_of_other_projects_each_fail_alone_naming_what_they_hold(tmp_path):
    """rosbag2's test bags (metadata v4–v8, mcap/sqlite3, split, no metadata) and ROS 1 bags of
    other robots hold no AMP topics: each is one failure row naming the missing topic and the bag's
    own topics; the split folder without metadata.yaml is one of them, read across its three files."""
    ws = Workspace(tmp_path / "ws")
    assert ingest([REAL / "ros2", REAL / "ros1"], ws) == 1
    failures = {f["episode_id"]: f for f in ws.failures().to_pylist()}
    bags = find_bags([REAL / "ros2", REAL / "ros1"])
    assert len(failures) == len(bags) == 20 and ws.episodes().num_rows == 0
    multiple = REAL / "ros2" / "rosbag2_py__test__resources__mcap__reindex_test_bags__multiple_files"
    assert multiple in bags and not any(b.parent == multiple for b in bags)
    for f in failures.values():
        assert f["error"] in ("MissingTopicError", "CameraInfoError"), f
        assert "the bag's topics:" in f["reason"], f["reason"]
    assert "/chatter" in failures[f"amp/{multiple.name}"]["reason"]
    assert "/joint_states" in failures["amp/kuka_test"]["reason"]
    with open_bag(multiple) as reader:  # the three files' messages, in time order
        stamps = [t for _, t, _ in reader.messages()]
    assert len(stamps) == 1324 + 1324 + 529 and stamps == sorted(stamps)


@pytest.mark.parametrize("fmt", ["ros1", "ros2-mcap", "ros2-sqlite", "mcap"])
def test_image_stamps_read_from_header_bytes_equal_the_deserialized_headers(tmp_path, fmt):
    """Pass 1 reads each image's stamp from its first bytes (no payload deserialization)."""
    from ingest.amp.messages import header_stamp_ns, raw_header_stamp_ns

    name = {"ros1": "b.bag", "mcap": "b.mcap"}.get(fmt, "b")
    for image in ("jpeg", "rgb8"):
        bag = write_sample_bag(tmp_path / image / name, fmt, SampleSpec(duration_s=0.5, image=image))
        with open_bag(bag) as reader:
            conns = [c for c in reader.connections if c.msgtype.endswith(("Image", "CameraInfo"))]
            stamps = [
                (raw_header_stamp_ns(raw, reader.is2), header_stamp_ns(reader.deserialize(raw, c.msgtype)))
                for c, _, raw in reader.messages(connections=conns)
            ]
        assert len(stamps) > 30 and all(a == b > 0 for a, b in stamps)
