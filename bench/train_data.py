"""Benchmark the trainer's data loading: the fast shard reader against LeRobot's own `LeRobotDataset`.

One run, same machine, same samples: a mixture of an AMP bag (three 640×480 cameras), an AgiBot
task (three 320×240 cameras) and an EgoVerse episode (one 320×240 camera) is ingested and exported,
then for each source the same `--samples` (shard, frame) keys, drawn at random with a fixed seed, are
built into training samples (`MixtureDataset`: 4 history frames 16 apart, the wrists, a 50-step chunk,
re-anchoring and normalization) once with `--loader fast` and once with `--loader lerobot`.
Reported per source: CPU-ms per sample (process CPU time, one worker = this process) and samples/s
per worker, and the ratio. Targets: ≥ 4× fewer CPU-ms than LeRobot's reader on every source, and
AMP-resolution samples ≤ 40 CPU-ms.

Then a short CPU training run (`train`, 2 loader workers, batch 8) reports the share of each step
spent waiting for its batch. Target: ≤ 30 %.

    .venv/bin/python bench/train_data.py [--samples 60] [--steps 30]
"""

import argparse
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("SVT_LOG", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from activescale.cli import main as cli  # noqa: E402
from samples.agibot import EpisodeSpec, write_sample_release  # noqa: E402
from samples.amp import SampleSpec, bag_path_for, write_sample_bag  # noqa: E402
from samples.egoverse import EpisodeSpec as EgoverseSpec  # noqa: E402
from samples.egoverse import write_sample_episode as write_egoverse  # noqa: E402


def build_mixture(root: Path) -> Path:
    ws = root / "ws"
    bag = write_sample_bag(bag_path_for(root / "bags", "b0", "ros1"), "ros1", SampleSpec(duration_s=8.0, seed=3))
    agibot = write_sample_release(
        root / "agibot", [EpisodeSpec(390, 1, 240), EpisodeSpec(390, 2, 240)], width=320, height=240, packed=True
    )
    egoverse = write_egoverse(
        root / "egoverse", EgoverseSpec("2026-03-15-14-22-10-000000", frames=240, width=320, height=240)
    )
    for args in (["amp", str(bag.parent)], ["agibot", str(agibot)], ["egoverse", str(egoverse.parent)]):
        assert cli(["ingest", *args, "--workspace", str(ws), "--workers", "1", "--no-progress"]) == 0
    out = root / "export"
    assert cli(["export", "lerobot", "--workspace", str(ws), "--out", str(out), "--name", "mix", "--no-progress"]) == 0
    return out / "mix"


def per_source(mixture_path: Path, samples: int) -> dict:
    from trainer.data import Mixture, MixtureDataset, SampleSettings

    mixture = Mixture.load(mixture_path)
    shards = mixture.manifest["shards"]
    normalization = mixture.normalization({s["source"] for s in shards})
    results = {}
    rng = np.random.default_rng(0)
    for i, shard in enumerate(shards):
        keys = [(i, int(f)) for f in rng.integers(0, int(shard["frames"]), samples)]
        row = {"cameras": len(shard["cameras"])}
        for loader in ("lerobot", "fast"):
            dataset = MixtureDataset(mixture, shards, normalization, SampleSettings(), loader=loader)
            dataset[keys[0]]  # opening the shard is not what a training step pays
            cpu0, wall0 = time.process_time(), time.perf_counter()
            for key in keys:
                dataset[key]
            cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
            row[f"{loader}_cpu_ms_per_sample"] = 1000 * cpu / len(keys)
            row[f"{loader}_samples_per_s_per_worker"] = len(keys) / wall
        row["cpu_ratio_lerobot_over_fast"] = row["lerobot_cpu_ms_per_sample"] / row["fast_cpu_ms_per_sample"]
        results[shard["source"]] = row
    return results


def data_wait(mixture_path: Path, out: Path, steps: int) -> dict:
    """A CPU training run with 2 loader workers: the share of step time spent waiting for batches
    (`data_wait_s` against `compute_s` in metrics.jsonl), from the third step on (workers start)."""
    from trainer.train import TrainOptions, train

    options = TrainOptions(mixture=str(mixture_path), steps=steps, batch_size=8, workers=2, threads=1, save_every=steps)
    result = train(options, out, progress=False)
    rows = [json.loads(line) for line in result.metrics.read_text().splitlines()][2:]
    wait = sum(r["data_wait_s"] for r in rows)
    compute = sum(r["compute_s"] for r in rows)
    return {
        "steps": len(rows),
        "data_wait_s": wait,
        "compute_s": compute,
        "data_wait_fraction": wait / (wait + compute),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--samples", type=int, default=60, help="samples per source and loader (default 60)")
    p.add_argument("--steps", type=int, default=30, help="steps of the training run (default 30)")
    p.add_argument("--keep", metavar="DIR", help="build the mixture here and keep it (reused if present)")
    args = p.parse_args()
    torch.set_num_threads(1)
    tmp = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="activescale-bench-"))
    try:
        mixture = tmp / "export" / "mix"
        if not (mixture / "mixture.json").exists():
            mixture = build_mixture(tmp)
        results = {"cpu_cores": os.cpu_count(), "per_source": per_source(mixture, args.samples)}
        shutil.rmtree(tmp / "run", ignore_errors=True)  # a kept mixture's earlier run
        results["training"] = data_wait(mixture, tmp / "run", args.steps)
        print(json.dumps(results, indent=2))
    finally:
        if not args.keep:
            shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
