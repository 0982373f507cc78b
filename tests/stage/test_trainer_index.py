"""The trainer's index does not grow with the frames a loader worker indexes (issue 29, item 4).

A synthetic mixture of replicated shards: one shard written with pyarrow (250 episodes of 1,000 frames,
the export's frame-table columns, one row group per episode, no videos: the index is what is measured)
and listed under many names in mixture.json, each name a symlink to it, so 10 M frames cost 250 k on
disk. A fresh process indexes 1 M frames (4 shards), another 10 M (40): each opens every shard's reader
as a worker does, reads items at the episode edges and in the middle, and draws balanced batches over
them. The reader once held every shard's frame table in numpy (≈303 B a frame: +2.7 GB from 1 M to
10 M); now a worker's RSS grows by less than `BOUND`. A child stops as soon as it passes its ceiling,
so the old reader fails here within a shard or two instead of allocating gigabytes.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import schemas
from schemas.manifest import MIXTURE_FORMAT

ROOT = Path(__file__).resolve().parents[2]
EPISODES, EPISODE_FRAMES = 250, 1000  # one shard: 250 k frames
BOUND = 64 << 20  # bytes of RSS the index may grow by from 1 M to 10 M frames
_F = schemas.EXPORT_FEATURES

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads RSS from /proc")


def _frame_table(episode: int, start: int, n: int) -> pa.Table:
    """One episode's rows with the export's frame-table columns (widths and types as exported)."""
    t = np.arange(n, dtype=np.float32) / 30.0

    def vectors(width: int, kind: str) -> pa.Array:
        values = np.zeros((n, width), np.float32 if kind == "f" else bool)
        values[:, 0] = t if kind == "f" else True
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), width)

    dim = schemas.STATE_DIM
    columns = {
        _F["state"]: vectors(dim, "f"),
        _F["state_mask"]: vectors(dim, "b"),
        "action": vectors(dim, "f"),
        _F["action_mask"]: vectors(dim, "b"),
        _F["camera_pose"]: vectors(9, "f"),
        _F["camera_pose_valid"]: pa.array(np.ones(n, bool)),
        "subtask_index": pa.array(np.where(np.arange(n) < n // 2, 0, -1).astype(np.int64)),
        "timestamp": pa.array(t),
        "frame_index": pa.array(np.arange(n, dtype=np.int64)),
        "episode_index": pa.array(np.full(n, episode, np.int64)),
        "index": pa.array(np.arange(start, start + n, dtype=np.int64)),
        "task_index": pa.array(np.full(n, episode % 2, np.int64)),
    }
    return pa.table(columns)


def _write_shard(shard: Path) -> None:
    """A LeRobot v3.0 folder as the trainer reads it: data, meta/episodes, tasks, subtasks, info."""
    (shard / "data" / "chunk-000").mkdir(parents=True)
    (shard / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    writer = None
    for e in range(EPISODES):
        table = _frame_table(e, e * EPISODE_FRAMES, EPISODE_FRAMES)
        writer = writer or pq.ParquetWriter(shard / "data" / "chunk-000" / "file-000.parquet", table.schema)
        writer.write_table(table)  # one row group per episode, as the export writes them
    writer.close()
    starts = np.arange(EPISODES, dtype=np.int64) * EPISODE_FRAMES
    episodes = {
        "episode_index": np.arange(EPISODES, dtype=np.int64),
        "length": np.full(EPISODES, EPISODE_FRAMES, np.int64),
        "dataset_from_index": starts,
        "dataset_to_index": starts + EPISODE_FRAMES,
    }
    pq.write_table(pa.table(episodes), shard / "meta" / "episodes" / "chunk-000" / "file-000.parquet")
    pq.write_table(
        pa.table({"task_index": [0, 1], "task": ["pick the cup", "open the drawer"]}), shard / "meta" / "tasks.parquet"
    )
    pq.write_table(pa.table({"subtask_index": [0], "subtask": ["reach"]}), shard / "meta" / "subtasks.parquet")
    features = {name: {} for name in _F.values()}
    info = {"codebase_version": "v3.0", "fps": 30, "features": features, "total_frames": EPISODES * EPISODE_FRAMES}
    (shard / "meta" / "info.json").write_text(json.dumps(info))


def write_replicated_mixture(root: Path, shards: int) -> Path:
    """mixture.json listing `shards` names, each a symlink to one written shard (alternately human and
    robot): its path."""
    root.mkdir(parents=True, exist_ok=True)
    _write_shard(root / "shard-0000")
    frames = EPISODES * EPISODE_FRAMES
    entries = []
    for k in range(shards):
        name = f"shard-{k:04d}"
        if k:
            (root / name).symlink_to("shard-0000", target_is_directory=True)
        group = ("human", "robot")[k % 2]
        entries.append(
            {
                "name": name,
                "path": name,
                "source": f"synthetic-{group}",
                "group": group,
                "robot_type": None,
                "episodes": EPISODES,
                "frames": frames,
                "fps": 30,
                "cameras": [],
                "episode_ids": [f"{name}/{e}" for e in range(EPISODES)],
                "clips": [[0, EPISODE_FRAMES]] * EPISODES,
            }  # fmt: skip
        )
    manifest = {
        "format": MIXTURE_FORMAT,
        "exporter": "tests",
        "window": {"history_offsets": [-48, -32, -16, 0], "chunk_length": 50, "history_camera": "front"},
        "group_weights": {"human": 0.5, "robot": 0.5},
        "normalization": {},
        "shards": entries,
    }
    (root / "mixture.json").write_text(json.dumps(manifest))
    return root / "mixture.json"


def rss() -> dict[str, int]:
    """This process's resident bytes (VmRSS) and the anonymous part of them (RssAnon)."""
    fields = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines() if ":" in line)
    return {key: int(fields[key].split()[0]) * 1024 for key in ("VmRSS", "RssAnon")}


def index_child() -> None:
    """A loader worker's index over the first `argv[2]` shards of mixture `argv[1]`, its RSS printed as
    JSON; it stops early (`"stopped_at"`, the frames indexed by then) once VmRSS passes `argv[3]` bytes."""
    from trainer.data import BalancedBatches, Mixture, MixtureDataset, SampleSettings

    mixture = Mixture.load(sys.argv[1])
    shards, ceiling = mixture.manifest["shards"][: int(sys.argv[2])], int(sys.argv[3])
    dataset = MixtureDataset(mixture, shards, {}, SampleSettings())
    frames, out = 0, {}
    for i, shard in enumerate(shards):
        n = int(shard["frames"])
        for frame in (0, 1, n // 2, n - 1, EPISODE_FRAMES - 1, EPISODE_FRAMES):
            item = dataset.item(i, frame)
            assert item["index"] == frame and item["task"] == dataset.task(i, frame)
            dataset.current_subtask(i, frame)
        frames += n
        if rss()["VmRSS"] > ceiling:
            out["stopped_at"] = frames
            break
    else:
        batches = BalancedBatches(shards, 64, seed=0)
        for step in range(4):
            for key in batches.draw(step):
                dataset.item(*key)
    print(json.dumps({"frames": frames, **out, **rss()}))


def measure(mixture: Path, shards: int, ceiling: int = 1 << 62) -> dict:
    """`index_child` in a fresh process: what it printed."""
    code = "from tests.stage.test_trainer_index import index_child; index_child()"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run(
        [sys.executable, "-c", code, str(mixture), str(shards), str(ceiling)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_a_workers_index_keeps_a_flat_rss_from_1m_to_10m_frames(tmp_path):
    mixture = write_replicated_mixture(tmp_path / "mix", 40)
    small = measure(mixture, 4)
    assert small["frames"] == 1_000_000 and "stopped_at" not in small
    large = measure(mixture, 40, ceiling=small["VmRSS"] + BOUND)
    assert "stopped_at" not in large, (
        f"RSS passed {small['VmRSS'] >> 20} + {BOUND >> 20} MiB after indexing {large['stopped_at']:,} frames"
    )
    assert large["frames"] == 10_000_000
    growth = large["VmRSS"] - small["VmRSS"]
    assert growth < BOUND, f"RSS grew {growth >> 20} MiB from 1 M to 10 M indexed frames ({small} → {large})"
    assert large["RssAnon"] - small["RssAnon"] < BOUND
