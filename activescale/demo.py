"""`make demo`: the whole job on built-in sample data.

Writes sample AMP bags (ROS 1 and ROS 2/MCAP, JPEG and raw images), a sample AgiBot World release
(packed into .tar shards like the Hub's), a sample RoboCOIN (LeRobot v2.1) dataset, sample EgoVerse
(Zarr v3) episodes and sample EgoLive episodes (our assumed layout), ingests all five sources into one
workspace, exports a LeRobot mixture, loads every shard with `lerobot.datasets.LeRobotDataset`
prints what it made, checks the export, curates the indoor-household clips and exports that
selection, runs a short mid-training of the bundled policy, and writes a Rerun recording of one episode.
"""

import argparse
import os
import shutil
from pathlib import Path

from activescale.cli import main as cli


def write_samples(bags: Path) -> list[Path]:
    from samples.amp import SampleSpec, bag_path_for, write_sample_bag

    variants = [("ros1", "jpeg", 0), ("ros2-mcap", "jpeg", 1), ("ros1", "rgb8", 2), ("mcap", "png", 3)]
    paths = []
    for fmt, image, seed in variants:
        path = bag_path_for(bags, f"amp_demo_{seed:02d}_{fmt.replace('-', '_')}_{image}", fmt)
        paths.append(write_sample_bag(path, fmt, SampleSpec(duration_s=4.0, image=image, seed=seed)))
    return paths


def write_agibot_sample(root: Path) -> Path:
    from samples.agibot import EpisodeSpec, write_sample_release

    specs = [EpisodeSpec(390, 648640, 90), EpisodeSpec(390, 648641, 90, commanded=(10, 80))]
    return write_sample_release(root, specs, width=320, height=240, packed=True)


def write_robocoin_sample(root: Path) -> Path:
    from samples.robocoin import write_sample_dataset

    return write_sample_dataset(root / "alpha_bot_2_press_the_button", robot_type="alpha_bot_2", episodes=2, frames=90)


def write_egoverse_sample(root: Path) -> Path:
    from samples.egoverse import EpisodeSpec, write_sample_episode

    write_sample_episode(root, EpisodeSpec("2026-03-15-14-22-10-000000", width=320, height=240))
    write_sample_episode(
        root,
        EpisodeSpec("2026-03-15-14-30-00-000000", embodiment="aria_bimanual", width=320, height=240, scene={"scene_desc": "home kitchen counter"}),
    )
    return root


def write_egolive_sample(root: Path) -> Path:
    from samples.egolive import EpisodeSpec, write_sample_release

    specs = [EpisodeSpec("episode_0001"), EpisodeSpec("episode_0002", domain="retail", scene="supermarket shelf", task="Restock the shelf")]
    return write_sample_release(root, specs, size=128)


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
        delta_timestamps={"observation.images.front": [k / fps for k in (-48, -32, -16, 0)], "action": [k / fps for k in range(50)]},
    )[len(ds) // 2]
    print(f"  window: front history {tuple(window['observation.images.front'].shape)}, action chunk {tuple(window['action'].shape)}")


def print_losses(metrics: Path) -> None:
    import json

    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    keys = [k for k in rows[0] if k not in ("step", "lr", "grad_norm", "seconds")]
    print(f"  losses over {len(rows)} steps ({metrics}):")
    for row in (rows[0], rows[len(rows) // 2], rows[-1]):
        print("    step {:>3}  ".format(row.get("step", "?")) + "  ".join(f"{k} {row[k]:.3f}" for k in keys if isinstance(row.get(k), (int, float))))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="demo_output", help="folder for bags, workspace and export (default demo_output)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    shutil.rmtree(out, ignore_errors=True)
    bags, workspace, export = out / "bags", out / "workspace", out / "export"
    print(f"writing sample AMP bags to {bags}")
    for p in write_samples(bags):
        print(f"  {p}")
    rc = cli(["ingest", "amp", str(bags), "--workspace", str(workspace), "--task", "find the cup behind the box and put it in the basket"])
    if rc:
        return rc
    agibot = write_agibot_sample(out / "agibot")
    print(f"wrote a sample AgiBot World release (tar shards) to {agibot}")
    rc = cli(["ingest", "agibot", str(agibot), "--workspace", str(workspace)])
    if rc:
        return rc
    robocoin = write_robocoin_sample(out / "robocoin")
    print(f"wrote a sample RoboCOIN (LeRobot v2.1) dataset to {robocoin}")
    rc = cli(["ingest", "robocoin", str(robocoin), "--workspace", str(workspace)])
    if rc:
        return rc
    egoverse = write_egoverse_sample(out / "egoverse")
    print(f"wrote sample EgoVerse episodes (Zarr v3) to {egoverse}")
    rc = cli(["ingest", "egoverse", str(egoverse), "--workspace", str(workspace)])
    if rc:
        return rc
    egolive = write_egolive_sample(out / "egolive")
    print(f"wrote sample EgoLive episodes (the project's assumed layout: stereo 60 fps) to {egolive}")
    rc = cli(["ingest", "egolive", str(egolive), "--workspace", str(workspace)])
    if rc:
        return rc
    rc = cli(["export", "lerobot", "--workspace", str(workspace), "--out", str(export), "--name", "demo"])
    if rc:
        return rc
    for shard in sorted(p for p in (export / "demo").iterdir() if p.is_dir() and not p.name.startswith(".")):
        load_and_describe(shard)
    print(f"\nmixture manifest: {export / 'demo' / 'mixture.json'}")
    rc = cli(["export", "lerobot", "--check", str(export / "demo")])
    if rc:
        return rc
    print("\ncurating: indoor household manipulation clips with valid camera trajectories (the paper's recipe)")
    rc = cli(["curate", "--filter", "indoor-household", "--workspace", str(workspace), "--name", "household"])
    if rc:
        return rc
    rc = cli(["export", "lerobot", "--workspace", str(workspace), "--out", str(export), "--name", "household", "--selection", "household"])
    if rc:
        return rc
    runs = out / "runs" / "mid"
    print("\nshort mid-training (human + robot 1:1) of the bundled policy on the sample mixture")
    rc = cli(["train", "--mixture", str(export / "demo" / "mixture.json"), "--preset", "mid", "--steps", "20", "--batch-size", "8", "--device", "cpu", "--threads", "1", "--out", str(runs), "--no-progress"])
    if rc:
        return rc
    print_losses(runs / "metrics.jsonl")
    first_amp = sorted(p.stem for p in (workspace / "frames" / "amp").glob("*.parquet"))[0]
    print("\nRerun recording of one episode (open it with .venv/bin/rerun FILE.rrd):")
    rc = cli(["view", f"amp/{first_amp}", "--workspace", str(workspace)])
    if rc:
        return rc
    return 0


if __name__ == "__main__":
    from activescale import exit_now

    exit_now(main())
