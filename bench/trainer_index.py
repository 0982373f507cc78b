"""Benchmark the trainer's index: a loader worker's RSS at 1 M and 10 M indexed frames, and an item's cost.

The mixture is the synthetic one of `tests/stage/test_trainer_index.py`: one shard of 250 episodes ×
1,000 frames (the export's frame-table columns, one row group per episode, no videos) listed under
many names, each a symlink to it. For each size a fresh process — a loader worker — opens the reader
of every shard (`MixtureDataset.reader`, what a worker's first items do), then builds `--items` items
at random (shard, frame) keys: nearly every one is in an episode not decoded yet. Reported per size:
VmRSS and RssAnon after opening and after the items, seconds to open a shard, µs per item (frame
table only: no video is decoded), and the growth from the smallest size to the largest.

    .venv/bin/python bench/trainer_index.py [--sizes 1,10] [--items 2000]
"""

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.stage.test_trainer_index import EPISODE_FRAMES, EPISODES, rss, write_replicated_mixture  # noqa: E402

SHARD_FRAMES = EPISODES * EPISODE_FRAMES


def child(mixture_path: str, shards: int, items: int) -> None:
    """One worker's index over the first `shards` shards: its RSS and timings, as one JSON line."""
    import numpy as np

    from trainer.data import Mixture, MixtureDataset, SampleSettings

    mixture = Mixture.load(mixture_path)
    entries = mixture.manifest["shards"][:shards]
    dataset = MixtureDataset(mixture, entries, {}, SampleSettings())
    before = rss()
    t0 = time.perf_counter()
    for i in range(len(entries)):
        dataset.reader(i)
    opened, open_s = rss(), (time.perf_counter() - t0) / len(entries)
    rng = np.random.default_rng(0)
    keys = zip(rng.integers(0, len(entries), items), rng.integers(0, SHARD_FRAMES, items))
    t0 = time.perf_counter()
    for shard, frame in keys:
        dataset.item(int(shard), int(frame))
    item_us = 1e6 * (time.perf_counter() - t0) / items
    row = {"frames": len(entries) * SHARD_FRAMES, "shards": len(entries), "open_s_per_shard": open_s}
    row |= {"item_us": item_us, "rss_before": before, "rss_opened": opened, "rss_after_items": rss()}
    print(json.dumps(row))


def measure(mixture: Path, shards: int, items: int) -> dict:
    """`child` in a fresh process."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    args = [sys.executable, __file__, "--child", str(mixture), str(shards), str(items)]
    done = subprocess.run(args, cwd=ROOT, env=env, capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(done.stderr[-3000:])
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sizes", default="1,10", help="millions of indexed frames, comma-separated (default 1,10)")
    p.add_argument("--items", type=int, default=2000, help="random items built per size (default 2000)")
    p.add_argument("--child", nargs=3, metavar=("MIXTURE", "SHARDS", "ITEMS"), help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.child:
        child(args.child[0], int(args.child[1]), int(args.child[2]))
        return
    sizes = [float(s) for s in args.sizes.split(",")]
    counts = [max(1, round(s * 1e6 / SHARD_FRAMES)) for s in sizes]
    tmp = Path(tempfile.mkdtemp(prefix="activescale-bench-"))
    try:
        mixture = write_replicated_mixture(tmp / "mix", max(counts))
        rows = [measure(mixture, n, args.items) for n in counts]
        first, last = rows[0]["rss_after_items"], rows[-1]["rss_after_items"]
        growth = {k: last[k] - first[k] for k in first}
        result = {"cpu_cores": os.cpu_count(), "sizes": rows, "growth_bytes_smallest_to_largest": growth}
        result["growth_bytes_per_frame"] = {
            k: v / max(1, rows[-1]["frames"] - rows[0]["frames"]) for k, v in growth.items()
        }
        print(json.dumps(result, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
