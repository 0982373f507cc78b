"""Issue 25's trainer items: hostile checkpoints and manifests are one-line errors, infer conditions a
robot frame as training did and masks what has no supervision, the normalization floor, resume keeps
its own settings, and curate's clip priorities weight the draw while batches stay 1:1."""

import json
import os
import shutil

import numpy as np
import pytest
import torch
from scipy.stats import chisquare

from activescale.cli import main as cli
from tests.stage import test_trainer as base
from trainer.config import TrainerError
from trainer.data import BalancedBatches, Mixture, MixtureDataset, SampleSettings, hash_words
from trainer.train import load_checkpoint
from transforms.normalize import ABSOLUTE_FLOOR, normalize, unnormalize
from transforms.sketch import StreamingStats

# The trainer tests' sample mixture and four-step co-training run (built once for this module too).
mixture, mid_run, one_thread = base.mixture, base.mid_run, base.one_thread
metrics, train_args = base.metrics, base.train_args


def error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("activescale: error: "), err
    return lines[0]


def linked_copy(mixture, dst):
    """The export folder, hard-linked (cheap), with a manifest of our own to edit."""
    shutil.copytree(mixture.root, dst, copy_function=os.link)
    (dst / "mixture.json").unlink()
    (dst / "mixture.json").write_text(json.dumps(mixture.manifest))
    return dst


def infer_args(checkpoint, mixture_root, episode, *extra):
    return ["infer", "--checkpoint", str(checkpoint), "--mixture", str(mixture_root), "--episode", episode,
            "--frame", "20", "--repeats", "1", *extra]  # fmt: skip


def episode_of(mixture, source):
    return next(e for s in mixture.manifest["shards"] if s["source"] == source for e in s["episode_ids"])


# -- 18. a checkpoint of the wrong structure -------------------------------------------------------


def _edit(ckpt, path, value=None, delete=False):
    *parents, last = path
    d = ckpt
    for key in parents:
        d = d[key]
    if delete:
        del d[last]
    else:
        d[last] = value


CORRUPTIONS = {
    "extra sample_settings key": (("sample_settings", "crop"), 8, False, "sample_settings has unknown key(s) crop"),
    "normalization without q01": (("normalization", "egoverse", "action", "q01"), None, True, "action has no q01"),
    "normalization of 22 dims": (
        ("normalization", "egoverse", "state", "q99"), [0.0] * 22, False, "state.q99 is not a list of 23 finite"
    ),
    "NaN in normalization": (("normalization", "amp", "action", "std"), [float("nan")] * 23, False, "finite"),
    "unknown option": (("options", "dropout"), 0.1, False, "options has unknown key(s) dropout"),
    "model config missing a key": (("options", "model", "heads"), None, True, "options.model has no heads"),
    "option of the wrong type": (("options", "lr"), "fast", False, "options.lr is 'fast', not float"),
    "missing top-level key": (("window",), None, True, "the checkpoint has no window"),
    "negative step": (("step",), -3, False, "step is -3"),
    "weights of another model": (("options", "model", "dim"), 64, False, "mis-shaped weight(s)"),
    "settings not the model's": (("sample_settings", "image_size"), 64, False, "do not match options.model"),
}  # fmt: skip


@pytest.mark.parametrize("case", list(CORRUPTIONS))
def test_a_checkpoint_of_the_wrong_structure_is_one_line_naming_the_file_and_the_problem(
    case, mid_run, mixture, tmp_path, capsys
):
    path, value, delete, expected = CORRUPTIONS[case]
    ckpt = torch.load(mid_run / "checkpoints" / "step-0000004.pt", weights_only=True)
    _edit(ckpt, path, value, delete)
    bad = tmp_path / "bad.pt"
    torch.save(ckpt, bad)
    assert cli(infer_args(bad, mixture.root, episode_of(mixture, "egoverse"))) == 2
    line = error_line(capsys)
    assert f"{bad}: not a usable checkpoint: " in line and expected in line, line
    out = tmp_path / "post"
    assert cli(train_args(mixture, out, "post", 1, "--init", str(bad))) == 2  # --init reads it the same way
    assert expected in error_line(capsys) and not (out / "checkpoints").exists()
    assert load_checkpoint(mid_run)["step"] == 4  # the untouched checkpoint still loads


def test_a_manifest_normalization_table_without_q01_is_one_line(mixture, tmp_path, capsys):
    root = linked_copy(mixture, tmp_path / "mix")
    manifest = json.loads((root / "mixture.json").read_text())
    del manifest["normalization"]["amp"]["state"]["q01"]
    (root / "mixture.json").write_text(json.dumps(manifest))
    assert cli(train_args(Mixture(root, manifest), tmp_path / "run", "mid", 1)) == 2
    assert f"{root / 'mixture.json'}: normalization['amp'].state has no q01" in error_line(capsys)


# -- 22. a shard path outside the export -----------------------------------------------------------


@pytest.mark.parametrize("where", ["parent", "absolute", "link out"])
def test_a_manifest_shard_path_outside_the_export_is_refused_by_train_and_infer(
    where, mixture, mid_run, tmp_path, capsys
):
    root = linked_copy(mixture, tmp_path / "mix")
    outside = tmp_path / "elsewhere"
    shutil.copytree(mixture.root / "amp-0000", outside, copy_function=os.link)
    manifest = json.loads((root / "mixture.json").read_text())
    shard = next(s for s in manifest["shards"] if s["source"] == "amp")
    if where == "parent":
        shard["path"] = "../elsewhere"
    elif where == "absolute":
        shard["path"] = str(outside)
    else:
        shutil.rmtree(root / "amp-0000")
        (root / "amp-0000").symlink_to(outside, target_is_directory=True)
    (root / "mixture.json").write_text(json.dumps(manifest))
    run = tmp_path / "run"
    assert cli(train_args(Mixture(root, manifest), run, "mid", 1)) == 2
    line = error_line(capsys)
    assert f"{root / 'mixture.json'}: shard 'amp-0000' path" in line
    assert not run.exists() or not any(run.rglob("*.pt"))  # nothing trained
    assert cli(infer_args(mid_run, root, episode_of(mixture, "egoverse"))) == 2  # even for another shard's episode
    assert "shard 'amp-0000' path" in error_line(capsys)


# -- 28. a robot frame is conditioned at inference as in training ----------------------------------


def test_infer_conditions_a_robot_frame_on_the_text_training_used_not_the_human_subtask_head(
    mixture, mid_run, tmp_path, capsys
):
    ckpt = load_checkpoint(mid_run)
    settings = SampleSettings(**ckpt["sample_settings"])
    vocab = tuple(ckpt["options"]["model"]["subtask_vocab"])
    seen = set()
    for source in ("amp", "agibot", "robocoin"):
        episode = episode_of(mixture, source)
        out = tmp_path / f"{source}.json"
        assert cli(infer_args(mid_run, mixture.root, episode, "--out", str(out))) == 0
        r = json.loads(out.read_text())
        shard, index = mixture.shard_of_episode(episode)
        dataset = MixtureDataset(mixture, [shard], ckpt["normalization"], settings, vocab)
        start, _ = dataset.episode_start(0, index)
        key = (0, start + 20)
        assert (r["conditioning"], r["conditioned_on"]) == dataset.conditioning(*key)  # what training used
        words = hash_words(r["conditioned_on"], settings.text_length, settings.text_buckets)
        assert torch.equal(dataset[key]["subtask_text"], torch.from_numpy(words))  # the sample's own words
        assert r["predicted_subtask"] in vocab and r["predicted_subtask"] != r["conditioned_on"]
        seen.add(r["conditioning"])
        again = tmp_path / f"{source}-given.json"  # the same words given by hand: the same chunk
        assert (
            cli(infer_args(mid_run, mixture.root, episode, "--subtask", r["conditioned_on"], "--out", str(again))) == 0
        )
        assert json.loads(again.read_text())["action"] == r["action"]
    assert "episode task" in seen  # AMP and RoboCOIN frames have no recorded subtask
    human = tmp_path / "human.json"
    assert cli(infer_args(mid_run, mixture.root, episode_of(mixture, "egoverse"), "--out", str(human))) == 0
    r = json.loads(human.read_text())
    assert r["conditioning"] == "predicted subtask" and r["conditioned_on"] == r["predicted_subtask"]


# -- 29. the normalization floor -------------------------------------------------------------------


def test_a_constant_dimension_with_a_rare_outlier_normalizes_to_a_bounded_value_and_normal_ones_do_not_change():
    rng = np.random.default_rng(0)
    v = rng.normal(2.0, 0.5, size=(1000, 23))
    v[:, 3] = 0.0  # constant at zero: the absolute floor
    v[:, 4] = 5.0  # constant away from zero: the relative floor (1 % of 5 = 0.05)
    v[7, 3], v[7, 4] = 1.0, 6.0  # one rare value each, below the 1 % quantile's reach
    acc = StreamingStats(23)
    acc.add(v, np.ones_like(v, bool))
    stats = acc.result()
    assert stats["q01"][3] == stats["q99"][3] == 0.0 and stats["q01"][4] == stats["q99"][4] == 5.0
    mask = np.ones((1, 23), bool)
    z = normalize(v[7:8], mask, stats, "quantile")[0]
    assert z[3] == pytest.approx(1.0 / (ABSOLUTE_FLOOR / 2))  # 200, not 1e8
    assert z[4] == pytest.approx(1.0 / (0.05 / 2))  # 40
    assert normalize(np.full((1, 23), 5.0), mask, stats)[0, 4] == 0.0  # the constant itself: the middle
    lo, hi = np.asarray(stats["q01"]), np.asarray(stats["q99"])
    normal = [d for d in range(23) if d not in (3, 4)]
    expected = 2 * (v[7, normal] - lo[normal]) / (hi[normal] - lo[normal]) - 1
    np.testing.assert_allclose(z[normal], expected, rtol=1e-12)  # unchanged
    for mode in ("quantile", "mean_std"):
        np.testing.assert_allclose(unnormalize(normalize(v, np.ones_like(v, bool), stats, mode), stats, mode), v)
    zs = normalize(np.full((1, 23), 1.0), mask, {**stats, "std": [0.0] * 23}, "mean_std")[0]
    assert np.all(np.abs(zs) <= np.abs(1.0 - np.asarray(stats["mean"])) / ABSOLUTE_FLOOR + 1e-9)
    np.testing.assert_allclose(
        normalize(v[:1], mask, stats, "mean_std")[0][normal],
        ((v[0] - np.asarray(stats["mean"])) / np.asarray(stats["std"]))[normal],
        rtol=1e-12,
    )


# -- 30. resume keeps its own settings -------------------------------------------------------------


def test_resume_refuses_flags_that_differ_from_the_checkpoint_and_a_larger_steps_keeps_the_schedule(
    mixture, mid_run, tmp_path, capsys
):
    run = tmp_path / "run"
    shutil.copytree(mid_run, run)
    before = metrics(run)
    at_two = str(run / "checkpoints" / "step-0000002.pt")
    flags = ["--lr", "0.001", "--accumulate", "2", "--precision", "bf16", "--batch-size", "8", "--dim", "64"]
    args = train_args(mixture, run, "mid", 4, "--resume", at_two, *flags[:6])
    args[args.index("--batch-size") + 1] = "8"  # train_args gave 4, the run's own
    assert cli(args) == 2
    line = error_line(capsys)
    for named in ("--lr 0.001 (checkpoint: 0.0003)", "--accumulate 2 (checkpoint: 1)", "--precision bf16",
                  "--batch-size 8 (checkpoint: 4)"):  # fmt: skip
        assert named in line, line
    assert cli(train_args(mixture, run, "mid", 4, "--resume", at_two, "--dim", "64")) == 2
    assert "--dim 64 (checkpoint: 32)" in error_line(capsys)
    assert metrics(run) == before and not (run / "checkpoints" / "step-0000003.pt").exists()  # nothing touched

    assert cli(train_args(mixture, run, "mid", 6, "--resume", "--save-every", "2")) == 0  # 4 → 6
    assert "steps 5-6 go on at its final rate 3e-05" in capsys.readouterr().out
    rows = metrics(run)
    assert [r["step"] for r in rows] == [1, 2, 3, 4, 5, 6] and rows[:4] == before
    assert [r["lr"] for r in rows[4:]] == pytest.approx([3e-5, 3e-5])  # the schedule's end, not a stretched cosine
    ckpt = load_checkpoint(run)
    assert (ckpt["step"], ckpt["options"]["steps"], ckpt["options"]["schedule_steps"]) == (6, 6, 4)

    post = tmp_path / "post"  # --init takes the checkpoint's architecture: a differing model flag is refused
    assert cli(train_args(mixture, post, "post", 1, "--init", str(mid_run), "--heads", "4")) == 2
    assert "--heads 4 (checkpoint: 2)" in error_line(capsys)


# -- 31. infer masks what has no supervision -------------------------------------------------------


def test_infer_gives_unsupervised_dimensions_as_masked_not_zero(mixture, mid_run, tmp_path, capsys):
    out = tmp_path / "human.json"
    assert cli(infer_args(mid_run, mixture.root, episode_of(mixture, "egoverse"), "--out", str(out))) == 0
    printed = capsys.readouterr().out
    r = json.loads(out.read_text())
    grippers = [r["names"].index("left_gripper.opening"), r["names"].index("right_gripper.opening")]
    mask = np.array(r["action_mask"])
    assert mask.shape == (50, 23) and not mask[:, grippers].any() and mask.sum() == 50 * 21
    assert all(row[d] is None for row in r["action"] for d in grippers)
    assert all(v is not None for row in r["action"] for d, v in enumerate(row) if d not in grippers)
    assert "left_gripper.opening=- right_gripper.opening=-" in printed and "opening=+0.000" not in printed
    robot = tmp_path / "robot.json"
    assert cli(infer_args(mid_run, mixture.root, episode_of(mixture, "amp"), "--out", str(robot))) == 0
    r = json.loads(robot.read_text())
    assert np.array(r["action_mask"]).all() and all(v is not None for row in r["action"] for v in row)


# -- 32. curate's clip priority weights the draw ---------------------------------------------------


PRIORITY_SHARDS = [
    {"name": "egoverse-0000", "group": "human", "frames": 40, "clips": [[0, 10], [5, 25], [0, 10]],
     "clip_priority": [1.0, 0.0, 3.0], "weight": 0.6},
    {"name": "egolive-0000", "group": "human", "frames": 30, "weight": 0.4},
    {"name": "amp-0000", "group": "robot", "frames": 50, "clips": [[0, 25], [0, 25]], "clip_priority": [0.2, 0.8]},
]  # fmt: skip


def test_clip_priority_weights_the_draw_within_a_shard_and_every_batch_stays_one_to_one():
    batches = BalancedBatches(PRIORITY_SHARDS, 8, seed=5, group_weights={"human": 1.0, "robot": 1.0})
    assert batches.weighted == ["egoverse-0000", "amp-0000"]
    keys = [batches.draw(step) for step in range(2000)]
    for batch in keys:  # exactly half human in every batch
        assert sum(PRIORITY_SHARDS[s]["group"] == "human" for s, _ in batch) == 4
    drawn = [k for batch in keys for k in batch]
    ego = np.array([f for s, f in drawn if s == 0])
    per_clip = np.array([(ego < 10).sum(), ((ego >= 10) & (ego < 30)).sum(), (ego >= 30).sum()])
    assert per_clip[1] == 0  # priority 0: never drawn
    assert chisquare(per_clip[[0, 2]], len(ego) * np.array([0.25, 0.75])).pvalue > 0.01  # 1·10 : 3·10
    assert chisquare(np.bincount(ego[ego < 10], minlength=10)).pvalue > 0.01  # uniform within a clip
    amp = np.array([f for s, f in drawn if s == 2])
    assert chisquare([(amp < 25).sum(), (amp >= 25).sum()], len(amp) * np.array([0.2, 0.8])).pvalue > 0.01
    humans = np.array([s for s, _ in drawn if s in (0, 1)])  # the shards' shares stay their weights
    assert chisquare(np.bincount(humans)[:2], len(humans) * np.array([0.6, 0.4])).pvalue > 0.01

    off = BalancedBatches(
        PRIORITY_SHARDS, 8, seed=5, group_weights={"human": 1.0, "robot": 1.0}, priority_weighting=False
    )
    plain = [{k: v for k, v in s.items() if k != "clip_priority"} for s in PRIORITY_SHARDS]
    reference = BalancedBatches(plain, 8, seed=5, group_weights={"human": 1.0, "robot": 1.0})
    assert off.weighted == [] and all(off.draw(k) == reference.draw(k) for k in range(50))  # off: the old draw

    bad = [{**PRIORITY_SHARDS[0], "clip_priority": [1.0, -2.0, 3.0]}, PRIORITY_SHARDS[2]]
    with pytest.raises(TrainerError, match="egoverse-0000: clip_priority is not a list of non-negative"):
        BalancedBatches(bad, 8, seed=0)
    short = [{**PRIORITY_SHARDS[0], "clips": [[0, 10], [0, 10], [0, 10]]}, PRIORITY_SHARDS[2]]
    with pytest.raises(TrainerError, match="do not describe the shard's clips"):
        BalancedBatches(short, 8, seed=0)


def test_a_shard_whose_clips_all_have_priority_0_is_never_drawn():
    """Its share goes to its group's other shards; a group left with none is refused in one line."""
    zero = {"name": "agibot-0000", "group": "robot", "frames": 60, "clips": [[0, 30], [0, 30]], "clip_priority": [0, 0]}
    shards = [*PRIORITY_SHARDS, zero]
    batches = BalancedBatches(shards, 8, seed=3, group_weights={"human": 1.0, "robot": 1.0})
    assert batches.left_out == ["agibot-0000"] and batches.weighted == ["egoverse-0000", "amp-0000"]
    drawn = [k for step in range(500) for k in batches.draw(step)]
    assert not any(s == 3 for s, _ in drawn)
    assert sum(shards[s]["group"] == "robot" for s, _ in drawn) == len(drawn) // 2  # still 1:1
    with pytest.raises(TrainerError, match="every robot shard's clips have curation priority 0 \\(agibot-0000\\)"):
        BalancedBatches([PRIORITY_SHARDS[0], zero], 8, seed=0)
    off = BalancedBatches([PRIORITY_SHARDS[0], zero], 8, seed=0, priority_weighting=False)
    assert any(s == 1 for s, _ in off.draw(0))  # uniform frames when switched off


def test_train_weights_a_mixture_that_carries_priorities_unless_switched_off(mixture, tmp_path, capsys):
    root = linked_copy(mixture, tmp_path / "mix")
    manifest = json.loads((root / "mixture.json").read_text())
    shard = next(s for s in manifest["shards"] if s["source"] == "egoverse")
    shard["clip_priority"] = [0.5] * len(shard["clips"])
    (root / "mixture.json").write_text(json.dumps(manifest))
    prioritized = Mixture(root, manifest)
    for switch, weighted in (([], [shard["name"]]), (["--priority-weighting", "off"], [])):
        out = tmp_path / f"run{len(switch)}"
        assert cli(train_args(prioritized, out, "mid", 1, *switch)) == 0
        assert json.loads((out / "config.json").read_text())["priority_weighted_shards"] == weighted
        assert ("drawing clips by curation priority within egoverse-0000" in capsys.readouterr().out) is bool(weighted)
        assert load_checkpoint(out)["options"]["priority_weighting"] is bool(weighted)
    assert cli(train_args(prioritized, tmp_path / "run0", "mid", 2, "--resume", "--priority-weighting", "off")) == 2
    assert "--priority-weighting off (checkpoint: on)" in error_line(capsys)


@pytest.mark.parametrize(
    "template, problem",
    [
        ("../../elsewhere/{video_key}.mp4", "must be a relative path inside"),
        ("videos/{video_key.__class__}/file-{file_index:03d}.mp4", "has field {video_key.__class__}"),
        ("videos/{video_key}/file-{file_index:0400000000d}.mp4", "formats file_index as '0400000000d'"),
    ],
)
def test_a_shard_video_template_that_escapes_or_is_not_lerobots_is_one_line(
    template, problem, mixture, tmp_path, capsys
):
    root = linked_copy(mixture, tmp_path / "mix")
    info_file = root / "amp-0000" / "meta" / "info.json"
    info = json.loads(info_file.read_text())
    info["video_path"] = template
    info_file.unlink()  # a hard link to the fixture's: write our own
    info_file.write_text(json.dumps(info))
    run = tmp_path / "run"
    assert cli(train_args(Mixture(root, mixture.manifest), run, "post", 1)) == 2
    line = error_line(capsys)
    assert f"{info_file} video_path: " in line and problem in line, line
    assert not any(run.rglob("*.pt"))
