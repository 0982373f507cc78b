"""`make demo`: the whole job on built-in sample data.

Writes sample AMP bags (ROS 1 and ROS 2/MCAP, JPEG and raw images), a sample AgiBot World release
(packed into .tar shards like the Hub's), a sample RoboCOIN (LeRobot v2.1) dataset, sample EgoVerse
(Zarr v3) episodes, sample EgoLive episodes (our assumed layout) and sample LeRobot datasets (SO-101,
v3.0 and v2.1), ingests those six sources into one workspace (Aria has no sample: no VRS writer),
exports a LeRobot mixture, loads every shard with `lerobot.datasets.LeRobotDataset`
prints what it made, checks the export, curates the indoor-household clips and exports that
selection, runs a short mid-training of the bundled policy, and writes a Rerun recording of one episode.
"""

import argparse
import importlib
import os
import shutil
from pathlib import Path

from activescale.cli import main as cli
from ingest import SOURCES
from schemas.names import MIXTURE_FILE


def load_and_describe(shard: Path) -> None:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    from lerobot.datasets import LeRobotDataset

    ds = LeRobotDataset(f"activescale/{shard.name}", root=shard, video_backend="pyav")
    fps = ds.meta.fps
    item = ds[len(ds) // 2]
    print(f"\nLeRobotDataset {shard}: {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames @ {fps} fps")
    for key, value in item.items():
        shape = tuple(value.shape) if hasattr(value, "shape") else repr(value)
        print(f"  {key:34s} {shape}")
    window = LeRobotDataset(
        f"activescale/{shard.name}",
        root=shard,
        video_backend="pyav",
        delta_timestamps={
            "observation.images.front": [k / fps for k in (-48, -32, -16, 0)],
            "action": [k / fps for k in range(50)],
        },
    )[len(ds) // 2]
    print(
        f"  window: front history {tuple(window['observation.images.front'].shape)}, "
        f"action chunk {tuple(window['action'].shape)}"
    )


def print_losses(metrics: Path) -> None:
    import json

    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    keys = [k for k in rows[0] if k not in ("step", "lr", "grad_norm", "seconds")]
    print(f"  losses over {len(rows)} steps ({metrics}):")
    for row in (rows[0], rows[len(rows) // 2], rows[-1]):
        print(
            "    step {:>3}  ".format(row.get("step", "?"))
            + "  ".join(f"{k} {row[k]:.3f}" for k in keys if isinstance(row.get(k), (int, float)))
        )


TRAIN = ["--preset", "mid", "--steps", "20", "--batch-size", "8", "--device", "cpu", "--threads", "1", "--no-progress"]


def _ingest_every_source(out: Path, workspace: Path) -> int:
    for source in SOURCES:  # every registered source, from its sample writer (samples/<source>.py)
        samples = importlib.import_module(f"samples.{source}")
        if not getattr(samples, "HAS_DEMO", True):  # a source no sample can be written for (aria: no VRS writer)
            print(f"no demo data for {source}: skipped")
            continue
        folder, options, written = samples.write_demo(out)
        print(f"wrote {written}")
        rc = cli(["ingest", source, str(folder), "--workspace", str(workspace), *options])
        if rc:
            return rc
    return 0


def _export_and_check(workspace: Path, export: Path) -> int:
    rc = cli(["export", "lerobot", "--workspace", str(workspace), "--out", str(export), "--name", "demo"])
    if rc:
        return rc
    for shard in sorted(p for p in (export / "demo").iterdir() if (p / "meta" / "info.json").is_file()):  # not openpi/
        load_and_describe(shard)
    print(f"\nmixture manifest: {export / 'demo' / MIXTURE_FILE}")
    return cli(["export", "lerobot", "--check", str(export / "demo")])


def _curate_and_export(workspace: Path, export: Path) -> int:
    print("\ncurating: indoor household manipulation clips with valid camera trajectories (the paper's recipe)")
    rc = cli(["curate", "--filter", "indoor-household", "--workspace", str(workspace), "--name", "household"])
    if rc:
        return rc
    selected = ["--name", "household", "--selection", "household"]
    return cli(["export", "lerobot", "--workspace", str(workspace), "--out", str(export), *selected])


def _train_briefly(export: Path, runs: Path) -> int:
    print("\nshort mid-training (human + robot 1:1) of the bundled policy on the sample mixture")
    rc = cli(["train", "--mixture", str(export / "demo" / MIXTURE_FILE), *TRAIN, "--out", str(runs)])
    if rc == 0:
        print_losses(runs / "metrics.jsonl")
    return rc


def _view_one(workspace: Path) -> int:
    first_amp = sorted(p.stem for p in (workspace / "frames" / "amp").glob("*.parquet"))[0]
    print("\nRerun recording of one episode (open it with .venv/bin/rerun FILE.rrd):")
    return cli(["view", f"amp/{first_amp}", "--workspace", str(workspace)])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument(
        "--out", default="demo_output", help="folder for bags, workspace and export (default demo_output)"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    workspace, export = out / "workspace", out / "export"
    steps = (
        lambda: _ingest_every_source(out, workspace),
        lambda: _export_and_check(workspace, export),
        lambda: _curate_and_export(workspace, export),
        lambda: _train_briefly(export, out / "runs" / "mid"),
        lambda: _view_one(workspace),
    )
    for step in steps:
        rc = step()
        if rc:
            return rc
    return 0


if __name__ == "__main__":
    from activescale import exit_now

    exit_now(main())
