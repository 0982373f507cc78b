"""Helpers shared by the stage and e2e tests: the command line as a test calls it, a workspace's rows and
failures by episode id, the small sample of all five sources in one workspace, and the textbook rotation
of a quaternion."""

from pathlib import Path

import numpy as np

from activescale.cli import main as cli


def command(*words, **options) -> list[str]:
    """`activescale WORDS --option value … --no-progress` as argv: `shard_frames=24` is `--shard-frames 24`,
    `concat_videos=True` the bare flag `--concat-videos`."""
    args = [str(w) for w in words]
    for key, value in options.items():
        flag = "--" + key.replace("_", "-")
        args += [flag] if value is True else [flag, str(value)]
    return [*args, "--no-progress"]


def ingest(source: str, path, ws, **options) -> int:
    """`activescale ingest SOURCE PATH --workspace WS …`: its exit status."""
    return cli(command("ingest", source, path, workspace=ws, **options))


def export_lerobot(ws, out, **options) -> int:
    """`activescale export lerobot --workspace WS --out OUT …`: its exit status."""
    return cli(command("export", "lerobot", workspace=ws, out=out, **options))


def rows(ws) -> dict[str, dict]:
    """The workspace's catalog rows by episode id."""
    return {r["episode_id"]: r for r in ws.episodes().to_pylist()}


def failed(ws) -> dict[str, dict]:
    """The workspace's failure rows by episode id."""
    return {f["episode_id"]: f for f in ws.failures().to_pylist()}


def ingest_five_sources(root: Path, ws: Path, amp: dict | None = None, **egoverse) -> None:
    """A small sample of every source written under `root` and ingested into `ws`, one worker each:
    `amp` adds options to the bag's ingest, `egoverse` overrides fields of its episode's spec."""
    from samples.agibot import EpisodeSpec, write_sample_release
    from samples.amp import SampleSpec, bag_path_for, write_sample_bag
    from samples.egolive import EpisodeSpec as EgoliveSpec
    from samples.egolive import write_sample_release as write_egolive
    from samples.egoverse import EpisodeSpec as EgoverseSpec
    from samples.egoverse import write_sample_episode as write_egoverse
    from samples.robocoin import write_sample_dataset

    bag = write_sample_bag(
        bag_path_for(root / "bags", "m0", "ros1"), "ros1", SampleSpec(duration_s=1.6, width=64, height=48, seed=3)
    )
    agibot = write_sample_release(
        root / "agibot", [EpisodeSpec(390, 1, 40), EpisodeSpec(390, 2, 35)], width=64, height=48, packed=True
    )
    robocoin = write_sample_dataset(
        root / "robocoin" / "alpha_bot_2_press", robot_type="alpha_bot_2", episodes=2, frames=30
    )
    spec = {"frames": 80, "width": 64, "height": 48, **egoverse}
    episode = write_egoverse(root / "egoverse", EgoverseSpec("2026-03-15-14-22-10-000000", **spec))
    egolive = write_egolive(root / "egolive", [EgoliveSpec("episode_0001", frames=120)], size=64)
    sources = (
        ("amp", bag.parent, amp or {}),
        ("agibot", agibot, {}),
        ("robocoin", robocoin, {}),
        ("egoverse", episode.parent, {}),
        ("egolive", egolive, {}),
    )
    for source, path, options in sources:
        assert ingest(source, path, ws, workers=1, **options) == 0


def quat_matrix(q: np.ndarray, order: str = "xyzw") -> np.ndarray:
    """Rotation matrix of a quaternion whose components are in `order` ("xyzw" or "wxyz"), the textbook
    formula (independent of scipy)."""
    parts = dict(zip(order, np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)))
    x, y, z, w = parts["x"], parts["y"], parts["z"], parts["w"]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )
