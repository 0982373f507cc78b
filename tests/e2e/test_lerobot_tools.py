"""Every exported shard works with LeRobot's own tools, unedited (ARCHITECTURE.md §5).

On a sample export of all five sources: LeRobot's `aggregate_datasets`, `MultiLeRobotDataset`,
`lerobot-edit-dataset` (delete_episodes, split, merge) and `lerobot-train` (ACT, and diffusion where
its defaults allow the features). Statistics are checked against an independent numpy computation on
the frames each result holds, masked values excluded:

- wherever LeRobot's result rests on one episode's statistics (delete down to one episode, split into
  single episodes) every statistic must equal the frames' exactly, quantiles included;
- where LeRobot merges several (aggregate, merge, MultiLeRobotDataset) it weights each part by its
  frame count and averages quantiles (lerobot 0.6.1's rule, huggingface/lerobot#4156): the result must
  equal that rule applied to the parts' exact statistics, and, on every dimension valid in every
  frame, min/max/mean/std must equal the pooled frames' exactly.
"""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from activescale.cli import main as cli
from export.check import check_export
from tests.helpers import export_lerobot

os.environ.setdefault("HF_HUB_OFFLINE", "1")

SOURCES = ("agibot", "amp", "egolive", "egoverse", "robocoin")
VALUE_FEATURES = {"observation.state": "valid.observation.state", "action": "valid.action"}
STATS = ("min", "max", "mean", "std", "q01", "q99")
BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def exports(tmp_path_factory):
    """A workspace of all five sources (two episodes each, small frames), exported twice: `whole`
    (one shard per source, both episodes) and `single` (one shard per episode, two per source)."""
    from samples.agibot import EpisodeSpec as AgibotEpisode
    from samples.agibot import write_sample_release as write_agibot
    from samples.amp import SampleSpec, bag_path_for, write_sample_bag
    from samples.egolive import EpisodeSpec as EgoliveEpisode
    from samples.egolive import write_sample_release as write_egolive
    from samples.egoverse import EpisodeSpec as EgoverseEpisode
    from samples.egoverse import write_sample_episode
    from samples.robocoin import write_sample_dataset

    root = tmp_path_factory.mktemp("lerobot_tools")
    ws = root / "workspace"
    for seed, fmt in enumerate(("ros1", "mcap")):
        write_sample_bag(
            bag_path_for(root / "bags", f"amp_{seed}", fmt),
            fmt,
            SampleSpec(duration_s=2.0, width=128, height=96, seed=seed),
        )
    write_agibot(
        root / "agibot",
        [AgibotEpisode(390, 1, 60), AgibotEpisode(390, 2, 60, commanded=(10, 50))],
        width=128,
        height=96,
    )
    write_sample_dataset(root / "robocoin" / "alpha_bot_2_press", episodes=2, frames=60)
    for name in ("2026-03-15-14-22-10-000000", "2026-03-15-14-30-00-000000"):
        write_sample_episode(root / "egoverse", EgoverseEpisode(name, width=128, height=96))
    write_egolive(
        root / "egolive", [EgoliveEpisode("episode_0001"), EgoliveEpisode("episode_0002", task="Restock the shelf")]
    )
    for source, folder in (
        ("amp", "bags"),
        ("agibot", "agibot"),
        ("robocoin", "robocoin"),
        ("egoverse", "egoverse"),
        ("egolive", "egolive"),
    ):
        assert cli(["ingest", source, str(root / folder), "--workspace", str(ws), "--no-progress"]) == 0
    out = root / "export"
    assert export_lerobot(ws, out, name="whole") == 0
    assert export_lerobot(ws, out, name="single", shard_frames=1) == 0
    return {"whole": out / "whole", "single": out / "single", "tmp": root}


# -- independent statistics ------------------------------------------------------------------------


def _frames(dataset_root: Path) -> pa.Table:
    return pa.concat_tables([pq.read_table(p) for p in sorted((dataset_root / "data").rglob("*.parquet"))])


def _array(table: pa.Table, key: str) -> np.ndarray:
    return np.stack(table.column(key).to_numpy(zero_copy_only=False)).astype(np.float64)


def masked_stats(values: np.ndarray, valid: np.ndarray) -> dict[str, np.ndarray]:
    """Per-dimension min … q99 of the valid values, NaN where a dimension has none."""
    out = {k: np.full(values.shape[1], np.nan) for k in STATS}
    for j in range(values.shape[1]):
        v = values[valid[:, j], j]
        if len(v):
            out["min"][j], out["max"][j], out["mean"][j], out["std"][j] = v.min(), v.max(), v.mean(), v.std()
            out["q01"][j], out["q99"][j] = np.quantile(v, [0.01, 0.99])
    return out


def lerobot_rule(parts: list[tuple[dict[str, np.ndarray], int]]) -> dict[str, np.ndarray]:
    """LeRobot 0.6.1's merge of parts' statistics, each weighted by its frame count (`count`)."""
    n = np.array([c for _, c in parts], dtype=np.float64)[:, None]
    get = {k: np.stack([s[k] for s, _ in parts]) for k in STATS}
    mean = (get["mean"] * n).sum(0) / n.sum()
    var = ((get["std"] ** 2 + (get["mean"] - mean) ** 2) * n).sum(0) / n.sum()
    return {
        "min": get["min"].min(0),
        "max": get["max"].max(0),
        "mean": mean,
        "std": np.sqrt(var),
        "q01": (get["q01"] * n).sum(0) / n.sum(),
        "q99": (get["q99"] * n).sum(0) / n.sum(),
    }


def episode_parts(table: pa.Table, key: str, shard_stats: dict[str, np.ndarray]) -> list[tuple[dict, int]]:
    """Each episode's exact statistics (a dimension it has no valid value of takes the shard's)."""
    parts = []
    episodes = table.column("episode_index").to_numpy()
    for e in np.unique(episodes):
        rows = table.filter(pc.equal(table.column("episode_index"), e))
        s = masked_stats(_array(rows, key), _array(rows, VALUE_FEATURES[key]).astype(bool))
        parts.append(({k: np.where(np.isnan(v), shard_stats[k], v) for k, v in s.items()}, rows.num_rows))
    return parts


def assert_stats(stats_json: dict, key: str, want: dict[str, np.ndarray], dims=None, what: str = "") -> None:
    dims = slice(None) if dims is None else dims
    for stat in want:
        np.testing.assert_allclose(
            np.asarray(stats_json[key][stat])[dims],
            want[stat][dims],
            rtol=1e-5,
            atol=1e-6,
            err_msg=f"{what} {key}.{stat}",
        )


def assert_exact_where_fully_valid(dataset_root: Path, what: str) -> int:
    """min/max/mean/std of stats.json equal the pooled frames' on every dimension valid in every frame;
    returns how many dimensions that was (EgoLive's sample loses every pose somewhere: none)."""
    stats = json.loads((dataset_root / "meta" / "stats.json").read_text())
    table = _frames(dataset_root)
    compared = 0
    for key, valid_key in VALUE_FEATURES.items():
        values, valid = _array(table, key), _array(table, valid_key).astype(bool)
        full = np.flatnonzero(valid.all(axis=0))
        pooled = masked_stats(values, valid)
        assert_stats(stats, key, {k: pooled[k] for k in ("min", "max", "mean", "std")}, full, what)
        compared += len(full)
    return compared


# -- the tools -------------------------------------------------------------------------------------


def test_the_sample_export_passes_check_with_lerobots_validation(exports):
    for name in ("whole", "single"):
        report = check_export(exports[name])
        assert report.ok, report.text()
        assert sorted({s.split("-")[0] for s in report.shards}) == list(SOURCES)


def test_aggregate_datasets_of_two_shards_of_each_source(exports):
    from lerobot.datasets import LeRobotDataset
    from lerobot.datasets.aggregate import aggregate_datasets

    single, exact = exports["single"], {}
    for source in SOURCES:
        shards = [single / f"{source}-0000", single / f"{source}-0001"]
        merged_root = exports["tmp"] / "aggregated" / source
        aggregate_datasets([f"local/{p.name}" for p in shards], f"local/{source}", roots=shards, aggr_root=merged_root)
        merged = LeRobotDataset(f"local/{source}", root=merged_root, video_backend="pyav")
        parts = [_frames(p) for p in shards]
        table = _frames(merged_root)
        assert len(merged) == table.num_rows == sum(t.num_rows for t in parts)
        for key in (*VALUE_FEATURES, *VALUE_FEATURES.values(), "observation.camera_pose", "timestamp", "frame_index"):
            np.testing.assert_array_equal(
                _array(table, key), np.concatenate([_array(t, key) for t in parts]), err_msg=f"{source} {key}"
            )
        item = merged[len(merged) - 1]  # the second shard's last frame decodes from its video
        assert item["episode_index"].item() == 1 and tuple(item["observation.images.front"].shape)[0] == 3
        stats = merged.meta.stats
        stats = {k: {s: np.asarray(v) for s, v in d.items()} for k, d in stats.items()}
        for key, valid_key in VALUE_FEATURES.items():
            shard_parts = [(masked_stats(_array(t, key), _array(t, valid_key).astype(bool)), t.num_rows) for t in parts]
            shard_parts = [
                ({k: np.nan_to_num(v) for k, v in s.items()}, n) for s, n in shard_parts
            ]  # all-masked: zeros
            assert_stats(stats, key, lerobot_rule(shard_parts), what=f"aggregate {source}")
        assert int(np.asarray(stats["observation.state"]["count"])[0]) == table.num_rows
        exact[source] = assert_exact_where_fully_valid(merged_root, f"aggregate {source}")
    assert all(exact[s] > 0 for s in ("agibot", "amp", "robocoin", "egoverse")), exact


def test_multi_lerobot_dataset_over_every_shard(exports):
    from lerobot.datasets import MultiLeRobotDataset

    whole = exports["whole"]
    paths = [s["path"] for s in json.loads((whole / "mixture.json").read_text())["shards"]]
    multi = MultiLeRobotDataset(paths, root=whole, video_backend="pyav")
    tables = [_frames(whole / p) for p in paths]
    assert len(multi) == sum(t.num_rows for t in tables)
    start = 0
    for p, t in zip(paths, tables):
        item = multi[start + t.num_rows - 1]
        np.testing.assert_allclose(item["observation.state"].numpy(), _array(t, "observation.state")[-1], err_msg=p)
        start += t.num_rows
    shard_stats = [json.loads((whole / p / "meta" / "stats.json").read_text()) for p in paths]
    want = lerobot_rule(
        [({k: np.asarray(s["action"][k]) for k in STATS}, t.num_rows) for s, t in zip(shard_stats, tables)]
    )
    assert_stats(
        {k: {s: np.asarray(v) for s, v in d.items()} for k, d in multi.stats.items()}, "action", want, what="multi"
    )


def _edit(*args: str) -> None:
    """`lerobot-edit-dataset ARGS` through its own entry point, in this process (the console script
    runs exactly this; one real console-script run is below)."""
    from lerobot.scripts import lerobot_edit_dataset

    argv = sys.argv
    sys.argv = ["lerobot-edit-dataset", *args]
    try:
        lerobot_edit_dataset.main()
    finally:
        sys.argv = argv


def _episode_stats_of(dataset_root: Path, key: str, shard_stats_of_source: dict) -> list[tuple[dict, int]]:
    return episode_parts(_frames(dataset_root), key, shard_stats_of_source)


def test_edit_dataset_delete_and_split_keep_exact_statistics(exports):
    whole, tmp = exports["whole"], exports["tmp"] / "edited"
    for source in SOURCES:
        shard = whole / f"{source}-0000"
        original = _frames(shard)
        kept = tmp / f"{source}-deleted"
        _edit(
            "--repo_id",
            f"local/{source}",
            "--root",
            str(shard),
            "--new_repo_id",
            f"local/{source}-deleted",
            "--new_root",
            str(kept),
            "--operation.type",
            "delete_episodes",
            "--operation.episode_indices",
            "[0]",
        )
        split = tmp / f"{source}-split"
        _edit(
            "--repo_id",
            f"local/{source}",
            "--root",
            str(shard),
            "--new_root",
            str(split),
            "--operation.type",
            "split",
            "--operation.splits",
            '{"first": [0], "second": [1]}',
        )
        for result, episode in ((kept, 1), (split / "first", 0), (split / "second", 1)):
            stats = json.loads((result / "meta" / "stats.json").read_text())
            rows = original.filter(pc.equal(original.column("episode_index"), episode))
            assert _frames(result).num_rows == rows.num_rows
            for key, valid_key in VALUE_FEATURES.items():
                exact = masked_stats(_array(rows, key), _array(rows, valid_key).astype(bool))
                have = ~np.isnan(exact["mean"])  # a dimension no frame supervises has nothing to equal
                assert have.any()
                assert_stats(stats, key, exact, np.flatnonzero(have), what=f"{result.name} ({source})")


def test_edit_dataset_merge_of_two_shards(exports):
    single, tmp, exact = exports["single"], exports["tmp"] / "merged", {}
    for source in SOURCES:
        shards = [single / f"{source}-0000", single / f"{source}-0001"]
        out = tmp / source
        _edit(
            "--new_repo_id",
            f"local/{source}-merged",
            "--new_root",
            str(out),
            "--operation.type",
            "merge",
            "--operation.repo_ids",
            json.dumps([f"local/{p.name}" for p in shards]),
            "--operation.roots",
            json.dumps([str(p) for p in shards]),
        )
        table = _frames(out)
        assert table.num_rows == sum(_frames(p).num_rows for p in shards)
        stats = json.loads((out / "meta" / "stats.json").read_text())
        for key, valid_key in VALUE_FEATURES.items():
            parts = []
            for p in shards:
                t = _frames(p)
                s = masked_stats(_array(t, key), _array(t, valid_key).astype(bool))
                parts.append(({k: np.nan_to_num(v) for k, v in s.items()}, t.num_rows))
            assert_stats(stats, key, lerobot_rule(parts), what=f"merge {source}")
        exact[source] = assert_exact_where_fully_valid(out, f"merge {source}")
    assert all(exact[s] > 0 for s in ("agibot", "amp", "robocoin", "egoverse")), exact


def test_edit_dataset_console_script_as_the_readme_shows(exports):
    shard, out = exports["whole"] / "egoverse-0000", exports["tmp"] / "console" / "egoverse-deleted"
    run = subprocess.run(
        [
            str(BIN / "lerobot-edit-dataset"),
            "--repo_id",
            "local/egoverse",
            "--root",
            str(shard),
            "--new_repo_id",
            "local/egoverse-deleted",
            "--new_root",
            str(out),
            "--operation.type",
            "delete_episodes",
            "--operation.episode_indices",
            "[1]",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )
    assert run.returncode == 0, run.stderr[-3000:]
    rows = _frames(shard)
    rows = rows.filter(pc.equal(rows.column("episode_index"), 0))
    exact = masked_stats(_array(rows, "observation.state"), _array(rows, "valid.observation.state").astype(bool))
    have = np.flatnonzero(~np.isnan(exact["mean"]))
    assert_stats(
        json.loads((out / "meta" / "stats.json").read_text()), "observation.state", exact, have, what="console"
    )


def _lerobot_train(shard: Path, policy: str, out: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            str(BIN / "lerobot-train"),
            f"--policy.type={policy}",
            f"--dataset.repo_id=local/{shard.name}",
            f"--dataset.root={shard}",
            "--dataset.video_backend=pyav",
            "--policy.device=cpu",
            "--policy.push_to_hub=false",
            "--policy.pretrained_backbone_weights=null",
            "--wandb.enable=false",
            "--steps=2",
            "--batch_size=2",
            "--num_workers=0",
            "--save_checkpoint=false",
            "--log_freq=1",
            f"--output_dir={out}",
        ],
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "HF_HUB_OFFLINE": "1"},
    )


def _losses(run: subprocess.CompletedProcess) -> list[float]:
    import re

    return [float(m) for m in re.findall(r"step:\d+ .*? loss:([-0-9.e+naif]+)", run.stdout + run.stderr)]


# A training run per kind of shard: a robot's three cameras (amp; agibot's shard has the same features),
# a human front camera (egoverse; egolive's likewise), a RoboCOIN robot's own camera layout. For every
# shard `--check` already builds the pre-processor lerobot-train makes for ACT from its features.
TRAINED = ("amp", "egoverse", "robocoin")


@pytest.mark.parametrize("source", TRAINED)
def test_lerobot_train_act_runs_two_steps(exports, source):
    run = _lerobot_train(exports["whole"] / f"{source}-0000", "act", exports["tmp"] / "train" / f"act-{source}")
    assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
    losses = _losses(run)
    assert len(losses) == 2 and np.isfinite(losses).all(), losses


@pytest.mark.parametrize("source", ("amp",))
def test_lerobot_train_diffusion_runs_two_steps(exports, source):
    pytest.importorskip("diffusers", reason="diffusion needs the lerobot-train extra (make setup installs it)")
    run = _lerobot_train(
        exports["whole"] / f"{source}-0000", "diffusion", exports["tmp"] / "train" / f"diffusion-{source}"
    )
    assert run.returncode == 0, (run.stdout + run.stderr)[-4000:]
    losses = _losses(run)
    assert len(losses) == 2 and np.isfinite(losses).all(), losses


# -- --check catches what LeRobot would reject -----------------------------------------------------


def _copy(exports, name: str) -> Path:
    dst = exports["tmp"] / "damaged" / name
    shutil.rmtree(dst, ignore_errors=True)
    shutil.copytree(exports["whole"] / "amp-0000", dst)
    return dst


def _problems(shard: Path) -> str:
    report = check_export(shard)
    assert not report.ok
    assert all(p.startswith(shard.name) for p in report.problems), report.problems
    return "\n".join(report.problems)


def test_check_fails_on_a_stats_json_lerobot_rejects(exports):
    shard = _copy(exports, "bad-count")
    stats = json.loads((shard / "meta" / "stats.json").read_text())
    stats["observation.state"]["count"] = [len(_frames(shard))] * 23  # the per-dimension counts of old exports
    (shard / "meta" / "stats.json").write_text(json.dumps(stats))
    assert "Shape of 'count' must be (1)" in _problems(shard)
    assert cli(["export", "lerobot", "--check", str(shard)]) == 1


def test_check_fails_on_a_missing_per_episode_stats_column(exports):
    shard = _copy(exports, "no-episode-stats")
    path = next((shard / "meta" / "episodes").rglob("*.parquet"))
    table = pq.read_table(path)
    pq.write_table(table.drop_columns(["stats/action/q01"]), path)
    assert "stats/action/q01" in _problems(shard)


def test_check_fails_on_features_no_policy_can_normalize(exports):
    shard = _copy(exports, "mask-as-state")
    info = json.loads((shard / "meta" / "info.json").read_text())
    info["features"]["observation.state_mask"] = info["features"].pop("valid.observation.state")
    (shard / "meta" / "info.json").write_text(json.dumps(info))
    for path in (shard / "data").rglob("*.parquet"):
        table = pq.read_table(path)
        pq.write_table(
            table.rename_columns(
                ["observation.state_mask" if c == "valid.observation.state" else c for c in table.column_names]
            ),
            path,
        )
    stats = json.loads((shard / "meta" / "stats.json").read_text())
    stats["observation.state_mask"] = stats.pop("valid.observation.state")
    (shard / "meta" / "stats.json").write_text(json.dumps(stats))
    problems = _problems(shard)
    assert "observation.state_mask (bool) is a policy STATE input" in problems
    assert "pre-processor fails" in problems


@pytest.mark.parametrize("victim", ["a video", "the data parquet", "the episodes parquet"])
def test_check_reports_a_missing_file_as_missing(exports, victim):
    shard = _copy(exports, f"missing-{victim.replace(' ', '-')}")
    pick = {
        "a video": "videos/*/*/*.mp4",
        "the data parquet": "data/*/*.parquet",
        "the episodes parquet": "meta/episodes/*/*.parquet",
    }
    path = sorted(shard.glob(pick[victim]))[0]
    path.unlink()
    problems = _problems(shard)
    assert "missing file" in problems and path.relative_to(shard).as_posix() in problems
    assert "Offline" not in problems and "Hub" not in problems


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda s: s["observation.images.front"]["mean"][0][0].__setitem__(0, 0.123), "observation.images.front.mean"),
        (lambda s: s["observation.camera_pose"]["max"].__setitem__(0, 99.0), "observation.camera_pose.max"),
        (lambda s: s["action"]["count"].__setitem__(0, 7), "action.count"),
    ],
)
def test_check_compares_every_statistic(exports, edit, words):
    shard = _copy(exports, f"edited-{words}")
    stats = json.loads((shard / "meta" / "stats.json").read_text())
    edit(stats)
    (shard / "meta" / "stats.json").write_text(json.dumps(stats))
    assert f"stats.json {words} differs" in _problems(shard)


def test_check_finds_videos_swapped_between_episodes(exports):
    shard = _copy(exports, "swapped")
    first, second = sorted((shard / "videos" / "observation.images.front").rglob("*.mp4"))[:2]
    a, b = first.read_bytes(), second.read_bytes()
    first.write_bytes(b)
    second.write_bytes(a)
    assert "another episode's video" in _problems(shard)


def test_check_recomputes_the_mixture_normalization(exports):
    export = exports["tmp"] / "edited-mixture"
    shutil.rmtree(export, ignore_errors=True)
    shutil.copytree(exports["whole"], export)
    manifest = json.loads((export / "mixture.json").read_text())
    manifest["normalization"]["egoverse"]["action"]["q99"][0] += 0.5
    (export / "mixture.json").write_text(json.dumps(manifest))
    report = check_export(export)
    assert not report.ok and "normalization[egoverse].action.q99 differs" in report.text()
    assert all(p.startswith("mixture.json") for p in report.problems)
