"""The bundled trainer on a real five-source sample mixture: loss goes down, masked supervision gives no
gradient, attention is block-causal over the history, batches are 1:1, post is AMP-only, resume is exact,
and inference returns a de-normalized chunk in the source's frame with its throughput."""

import json
import shutil

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from activescale.cli import main as cli
from tests.helpers import export_lerobot, ingest_five_sources
from trainer.data import (
    BalancedBatches,
    Mixture,
    MixtureDataset,
    SampleSettings,
    collate,
    select_shards,
    subtask_vocabulary,
)
from trainer.model import CameraTokenPolicy, ModelConfig, block_causal_mask
from trainer.objective import PRESETS, loss_terms, sample_flow
from trainer.train import TrainOptions, build_model, load_checkpoint, train

TINY = dict(dim=32, depth=2, expert_depth=1, heads=2, image_size=16, patch_size=4)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    # Tiny matrices: intra-op threads only add synchronisation cost on a small CI machine.
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def mixture(tmp_path_factory):
    root = tmp_path_factory.mktemp("trainer")
    ingest_five_sources(root, root / "ws", amp={"codec": "h264"})
    assert export_lerobot(root / "ws", root / "export", name="mix") == 0
    return Mixture.load(root / "export" / "mix")


def train_args(mixture, out, preset, steps, *extra, workers=0):
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in TINY.items()]
    return ["train", "--mixture", str(mixture.root / "mixture.json"), "--preset", preset, "--steps", str(steps),
            "--batch-size", "4", "--out", str(out), "--workers", str(workers), "--no-progress",
            *flags, *extra]  # fmt: skip


@pytest.fixture(scope="module")
def mid_run(mixture, tmp_path_factory):
    """Four co-training steps through the CLI, checkpointed every two."""
    out = tmp_path_factory.mktemp("mid") / "run"
    assert cli(train_args(mixture, out, "mid", 4, "--save-every", "2")) == 0
    return out


def metrics(run):
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def synthetic_batch(config: ModelConfig, batch: int = 6, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random inputs with every kind of supervision present: humans (no wrists, subtasks) and robots."""
    g = torch.Generator().manual_seed(seed)
    h, k, a, s = config.history, config.chunk_length, config.action_dim, config.image_size
    human = torch.arange(batch) % 2 == 0
    first = torch.zeros(batch, h, dtype=torch.bool)
    first[:, 0] = True
    return {
        "front": torch.rand(batch, h, 3, s, s, generator=g),
        "front_valid": torch.ones(batch, h, dtype=torch.bool),
        "first_frame": first,
        "wrist": torch.rand(batch, config.wrist_views, 3, s, s, generator=g) * ~human[:, None, None, None, None],
        "wrist_present": ~human[:, None].expand(batch, config.wrist_views).clone(),
        "camera_target": torch.randn(batch, h, 9, generator=g),
        "camera_valid": torch.ones(batch, h, dtype=torch.bool),
        "state": torch.randn(batch, a, generator=g),
        "state_mask": torch.ones(batch, a, dtype=torch.bool),
        "action": torch.randn(batch, k, a, generator=g),
        "action_mask": torch.ones(batch, k, a, dtype=torch.bool),
        "text": torch.randint(1, config.text_buckets, (batch, config.text_length), generator=g),
        "subtask": torch.where(human, torch.randint(0, len(config.subtask_vocab), (batch,), generator=g), -1),
        "subtask_text": torch.randint(1, config.text_buckets, (batch, config.text_length), generator=g),
        "human": human,
    }


def test_a_few_steps_on_the_sample_mixture_lower_the_loss(mixture, tmp_path):
    preset = PRESETS["mid"]
    shards = select_shards(mixture, preset.sources, preset.groups, "mid")
    vocab = subtask_vocabulary(mixture, shards)
    config = ModelConfig(subtask_vocab=vocab)  # the default size (64-d tokens, 32x32 views): the one users get
    dataset = MixtureDataset(
        mixture, shards, mixture.normalization({s["source"] for s in shards}), SampleSettings(config.image_size), vocab
    )
    held_out = collate([dataset[key] for key in BalancedBatches(shards, 12, seed=99).draw(0)])
    noise, tau = sample_flow(held_out["action"], torch.Generator().manual_seed(1))

    def evaluate(model):
        model.eval()
        with torch.no_grad():
            return {k: float(v) for k, v in loss_terms(model, held_out, preset, noise=noise, tau=tau).items()}

    before = evaluate(build_model(config, seed=0))
    result = train(
        TrainOptions(mixture=str(mixture.root), preset="mid", steps=12, batch_size=8, lr=2e-3, warmup=0),
        tmp_path,
        progress=False,
        log=lambda *_: None,
    )
    trained = build_model(config, seed=0)
    trained.load_state_dict(load_checkpoint(result.checkpoint)["model"])
    after = evaluate(trained)
    assert after["total"] < 0.9 * before["total"], (before, after)
    for term in ("flow_h", "flow_r", "cam"):  # (subtask_h over ~6 human samples is too noisy to compare alone)
        assert after[term] < before[term], (term, before, after)


def test_each_loss_term_is_zero_and_gives_no_gradient_where_its_supervision_is_masked():
    config = ModelConfig(**TINY, subtask_vocab=("reach", "grasp", "place"))
    model = CameraTokenPolicy(config)
    params = list(model.parameters())

    def grads(batch, preset, term):
        noise, tau = sample_flow(batch["action"], torch.Generator().manual_seed(3))
        terms = loss_terms(model, batch, PRESETS[preset], noise=noise, tau=tau)
        g = torch.autograd.grad(terms[term], params, allow_unused=True)
        return terms, max((x.abs().max().item() for x in g if x is not None), default=0.0)

    def without(batch, term):
        b = {k: v.clone() for k, v in batch.items()}
        if term == "flow_h":
            b["action_mask"][b["human"]] = False
        elif term == "flow_r":
            b["action_mask"][~b["human"]] = False
        elif term == "flow":
            b["action_mask"][:] = False
        elif term == "cam":
            b["camera_valid"][:] = False
        elif term == "subtask_h":
            b["subtask"][:] = -1
        return b

    batch = synthetic_batch(config)
    for preset, term in (
        ("mid", "flow_h"),
        ("mid", "flow_r"),
        ("mid", "cam"),
        ("mid", "subtask_h"),
        ("post", "flow"),
        ("post", "cam"),
    ):
        full, full_grad = grads(batch, preset, term)
        assert full[term] > 0 and full_grad > 0, term  # supervised: the term really trains something
        masked, masked_grad = grads(without(batch, term), preset, term)
        assert masked[term].item() == 0.0 and masked_grad == 0.0, term
        others = [k for k in PRESETS[preset].terms if k != term]
        assert all(masked[k] > 0 for k in others), (term, masked)  # only that term went away

    # Values where the camera target is invalid do not matter.
    b = synthetic_batch(config)
    b["camera_valid"][:, :2] = False
    noise, tau = sample_flow(b["action"], torch.Generator().manual_seed(4))
    reference = loss_terms(model, b, PRESETS["mid"], noise=noise, tau=tau)["cam"]
    b["camera_target"][:, :2] = 1e3
    assert loss_terms(model, b, PRESETS["mid"], noise=noise, tau=tau)["cam"].item() == pytest.approx(reference.item())


def test_attention_is_block_causal_a_camera_token_never_sees_a_later_frame():
    config = ModelConfig(**TINY, subtask_vocab=("a",))
    model = CameraTokenPolicy(config).eval()
    batch = synthetic_batch(config, batch=3)
    with torch.no_grad():
        base = model.encode(batch).camera_hidden
        for h in range(config.history):
            changed = {**batch, "front": batch["front"].clone()}
            changed["front"][:, h] = torch.rand_like(changed["front"][:, h])
            out = model.encode(changed).camera_hidden
            torch.testing.assert_close(out[:, :h], base[:, :h], rtol=0, atol=1e-6)  # earlier camera tokens: untouched
            assert (out[:, h:] - base[:, h:]).abs().amax(dim=-1).min() > 1e-4  # this one and later ones see it

        # A padded history frame (outside the episode) is seen by no valid token, not even the action expert.
        padded = {
            **batch,
            "front_valid": batch["front_valid"].clone(),
            "first_frame": torch.zeros_like(batch["first_frame"]),
        }
        padded["front_valid"][:, 0] = False
        padded["first_frame"][:, 1] = True
        noisy, tau = torch.randn(3, config.chunk_length, config.action_dim), torch.full((3,), 0.5)
        p0 = model.encode(padded)
        v0 = model.velocity(p0, noisy, tau)
        padded["front"] = padded["front"].clone()
        padded["front"][:, 0] = torch.rand_like(padded["front"][:, 0])
        p1 = model.encode(padded)
        torch.testing.assert_close(p1.camera_hidden[:, 1:], p0.camera_hidden[:, 1:], rtol=0, atol=1e-6)
        torch.testing.assert_close(model.velocity(p1, noisy, tau), v0, rtol=0, atol=1e-6)

    block = model.block
    mask = block_causal_mask(block, torch.ones(1, block.numel(), dtype=torch.bool))[0]
    for h, slot in enumerate(model.camera_slots.tolist()):
        assert not mask[slot, block > h].any() and mask[slot, block <= h].all()
    context = block == config.history
    history = block < config.history
    subtask_words = block == config.history + 1
    assert mask[context][:, history].all()  # wrist, language, state and the subtask query see the history
    assert not mask[~subtask_words][:, subtask_words].any()  # no one before the subtask's words sees them
    assert mask[subtask_words][:, ~subtask_words].all()  # and they see everything before them
    assert subtask_words.sum() == config.text_length and model.subtask_query_slot == int(subtask_words.nonzero()[0]) - 1


def test_balanced_batches_hold_human_and_robot_one_to_one(mixture):
    shards = select_shards(mixture, None, ("human", "robot"), "mid")
    human = np.array([s["group"] == "human" for s in shards])
    batches = BalancedBatches(shards, 8, seed=5, group_weights=mixture.manifest["group_weights"])
    draws = [batches.draw(step) for step in range(300)]
    for keys in draws:
        assert human[[s for s, _ in keys]].sum() == 4
        assert all(0 <= f < shards[s]["frames"] for s, f in keys)
    counts = np.bincount([s for keys in draws for s, _ in keys], minlength=len(shards)) / (300 * 8)
    weights = np.array([s["weight"] for s in shards])
    np.testing.assert_allclose(counts, weights, atol=0.03)  # within a group, shards by their manifest weight
    assert batches.draw(17) == BalancedBatches(shards, 8, seed=5).draw(17)  # a function of (seed, step)
    odd = BalancedBatches(shards, 7, seed=5)
    humans = [human[[s for s, _ in odd.draw(step)]].sum() for step in range(400)]
    assert set(humans) == {3, 4} and abs(np.mean(humans) / 7 - 0.5) < 0.03

    settings = SampleSettings(image_size=16)
    dataset = MixtureDataset(
        mixture,
        shards,
        mixture.normalization({s["source"] for s in shards}),
        settings,
        subtask_vocabulary(mixture, shards),
    )
    batch = collate([dataset[key] for key in draws[0]])
    assert int(batch["human"].sum()) == 4
    assert not batch["wrist_present"][batch["human"]].any() and batch["wrist_present"][~batch["human"]].all()
    assert batch["front"].shape == (8, 4, 3, 16, 16) and batch["action"].shape == (8, 50, 23)


def test_post_preset_uses_amp_shards_only_and_starts_from_a_mid_checkpoint(mixture, mid_run, tmp_path, capsys):
    shards = select_shards(mixture, PRESETS["post"].sources, PRESETS["post"].groups, "post")
    assert {s["source"] for s in shards} == {"amp"}
    batches = BalancedBatches(shards, 8, seed=0)
    assert all(shards[s]["source"] == "amp" for step in range(50) for s, _ in batches.draw(step))

    out = tmp_path / "post"
    assert cli(train_args(mixture, out, "post", 2, "--init", str(mid_run))) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["shards"] == [s["name"] for s in shards]
    assert set(metrics(out)[0]) >= {"flow", "cam", "total"} and "flow_h" not in metrics(out)[0]
    post, mid = load_checkpoint(out), load_checkpoint(mid_run)
    assert post["options"]["model"] == mid["options"]["model"]  # same architecture and subtask vocabulary
    assert set(post["normalization"]) == {"amp"}

    # A mixture without AMP shards: a clear error naming what is missing.
    manifest = dict(mixture.manifest, shards=[s for s in mixture.manifest["shards"] if s["source"] != "amp"])
    (tmp_path / "no_amp").mkdir()
    (tmp_path / "no_amp" / "mixture.json").write_text(json.dumps(manifest))
    capsys.readouterr()
    assert (
        cli(
            [
                "train",
                "--mixture",
                str(tmp_path / "no_amp"),
                "--preset",
                "post",
                "--steps",
                "1",
                "--out",
                str(tmp_path / "x"),
                "--no-progress",
            ]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "--preset post trains on amp shards" in err and "has none" in err


def test_a_checkpoint_resumes_to_the_same_step_and_loss(mid_run, mixture, tmp_path):
    full = metrics(mid_run)
    assert [r["step"] for r in full] == [1, 2, 3, 4]
    assert all({"subtask_h", "flow_h", "flow_r", "cam", "total"} <= set(r) for r in full)
    curve = cv2.imread(str(mid_run / "loss_curve.png"))
    assert curve is not None and curve.shape[2] == 3
    assert sorted(p.name for p in (mid_run / "checkpoints").iterdir()) == ["step-0000002.pt", "step-0000004.pt"]

    run = tmp_path / "run"
    shutil.copytree(mid_run, run)
    at_two = load_checkpoint(run / "checkpoints" / "step-0000002.pt")
    assert at_two["step"] == 2 and at_two["losses"]["total"] == pytest.approx(full[1]["total"], abs=0)
    # Resume from step 2 (with a loader worker this time: batches do not depend on who loads them).
    assert (
        cli(train_args(mixture, run, "mid", 4, "--resume", str(run / "checkpoints" / "step-0000002.pt"), workers=1))
        == 0
    )
    resumed = metrics(run)
    assert [r["step"] for r in resumed] == [1, 2, 3, 4]
    for a, b in zip(full, resumed):
        for term in ("subtask_h", "flow_h", "flow_r", "cam", "total"):
            assert b[term] == pytest.approx(a[term], rel=1e-6, abs=1e-7), (a["step"], term)
    uninterrupted, again = (
        load_checkpoint(mid_run / "checkpoints" / "step-0000004.pt"),
        load_checkpoint(run / "checkpoints" / "step-0000004.pt"),
    )
    assert again["step"] == 4
    for name, tensor in uninterrupted["model"].items():
        torch.testing.assert_close(again["model"][name], tensor, rtol=1e-5, atol=1e-6)


def test_infer_gives_a_denormalized_chunk_in_the_source_frame_and_its_throughput(mixture, mid_run, tmp_path, capsys):
    episode = next(e for s in mixture.manifest["shards"] if s["source"] == "egoverse" for e in s["episode_ids"])
    out = tmp_path / "chunk.json"
    assert (
        cli(
            [
                "infer",
                "--checkpoint",
                str(mid_run),
                "--mixture",
                str(mixture.root),
                "--episode",
                episode,
                "--frame",
                "20",
                "--repeats",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    printed = capsys.readouterr().out
    assert "actions/s on cpu" in printed
    r = json.loads(out.read_text())
    vocab = load_checkpoint(mid_run)["options"]["model"]["subtask_vocab"]
    assert r["predicted_subtask"] in vocab and r["conditioned_on"] == r["predicted_subtask"]
    assert f"predicted subtask: {r['predicted_subtask']}" in printed
    assert r["recorded_subtask"] in vocab  # this EgoVerse frame has one
    other = tmp_path / "other.json"
    given = ["--subtask", "put the lid on the pot", "--out", str(other), "--repeats", "1"]
    assert cli(["infer", "--checkpoint", str(mid_run), "--mixture", str(mixture.root), "--episode", episode,
                "--frame", "20", *given]) == 0  # fmt: skip
    r_other = json.loads(other.read_text())
    assert r_other["conditioned_on"] == "put the lid on the pot"
    assert r_other["predicted_subtask"] == r["predicted_subtask"]  # the head does not see the given words

    def chunk(result):  # masked dimensions (null) as NaN
        return np.array([[np.nan if v is None else v for v in row] for row in result["action"]])

    assert not np.allclose(chunk(r_other), chunk(r), equal_nan=True)  # another subtask, another chunk
    action = chunk(r)
    assert action.shape == (50, 23) and r["actions_per_second"] > 0
    assert np.isfinite(action[np.array(r["action_mask"])]).all()  # the rest (grippers) is masked: null
    assert "world frame" in r["reference_frame"]
    # The recorded chunk went through the training path (re-anchor, normalize) and back (de-normalize,
    # de-anchor): it must be the episode's own world-frame actions again.
    table = pq.read_table(mixture.root / "egoverse-0000/data/chunk-000/file-000.parquet").to_pydict()
    raw = np.asarray(table["action"])[20:70]
    raw_mask = np.asarray(table["valid.action"])[20:70]
    recorded = np.array([[np.nan if v is None else v for v in row] for row in r["recorded_action"]])[: len(raw)]
    for block in (slice(0, 7), slice(7, 14), slice(14, 21)):
        rows = raw_mask[:, block].all(axis=1)
        assert rows.any()
        np.testing.assert_allclose(recorded[rows, block][:, :3], raw[rows, block][:, :3], atol=1e-5)
        dots = np.abs(np.einsum("ij,ij->i", recorded[rows, block][:, 3:], raw[rows, block][:, 3:]))
        np.testing.assert_allclose(dots, 1.0, atol=1e-5)  # the same rotation (q or −q)

    assert cli(["infer", "--checkpoint", str(mid_run), "--mixture", str(mixture.root), "--episode", "nope/x"]) == 2
    assert "episode 'nope/x' is in no shard" in capsys.readouterr().err


def test_the_current_subtask_conditions_the_action_expert_but_never_reaches_the_subtask_head(mixture, tmp_path):
    """π0.5's hierarchy: the sample's subtask words reach the action expert (another subtask, another
    chunk); a robot sample without subtasks is conditioned on its task, so renaming subtasks leaves it
    alone; and the subtask head cannot read the words it is asked to predict."""
    preset = PRESETS["mid"]
    shards = select_shards(mixture, preset.sources, preset.groups, "mid")
    vocab = subtask_vocabulary(mixture, shards)
    assert vocab
    settings = SampleSettings(image_size=TINY["image_size"])
    norm = mixture.normalization({s["source"] for s in shards})
    model = build_model(
        ModelConfig(
            **TINY,
            history=len(mixture.window.history_offsets),
            chunk_length=mixture.window.chunk_length,
            subtask_vocab=vocab,
        ),
        seed=0,
    ).eval()

    renamed = tmp_path / "renamed"  # the same mixture with every subtask text changed
    shutil.copytree(mixture.root, renamed)
    for s in shards:
        path = renamed / s["path"] / "meta" / "subtasks.parquet"
        if path.exists():
            table = pq.read_table(path)
            texts = [f"wipe the table then {t}" for t in table.column("subtask").to_pylist()]
            pq.write_table(table.set_column(table.schema.get_field_index("subtask"), "subtask", [texts]), path)
    datasets = [MixtureDataset(m, shards, norm, settings, vocab) for m in (mixture, Mixture.load(renamed))]

    def key_where(pred):
        for i, s in enumerate(shards):
            for frame in range(0, int(s["frames"]), 7):
                if pred(s, datasets[0][(i, frame)]):
                    return i, frame
        raise AssertionError("no such sample")

    human_key = key_where(lambda s, x: s["group"] == "human" and int(x["subtask"]) >= 0)
    robot_key = key_where(lambda s, x: s["source"] == "amp")
    noise = torch.randn(
        1, model.config.chunk_length, model.config.action_dim, generator=torch.Generator().manual_seed(1)
    )
    for key, changes in ((human_key, True), (robot_key, False)):
        before, after = (collate([d[key]]) for d in datasets)
        assert torch.equal(before["text"], after["text"])  # the task is the same
        assert torch.equal(before["subtask_text"], after["subtask_text"]) is not changes
        chunks = [model.generate(b, 3, noise=noise) for b in (before, after)]
        assert (not torch.allclose(chunks[0], chunks[1], atol=1e-6)) is changes
        if not changes:
            assert torch.equal(chunks[0], chunks[1])
            assert torch.equal(before["subtask_text"], before["text"])  # no subtask: the task conditions
        with torch.no_grad():
            logits = [model.encode(b).subtask_logits for b in (before, after)]
        torch.testing.assert_close(logits[0], logits[1], rtol=0, atol=1e-6)  # the head never sees the words
    assert model.predict_subtask(collate([datasets[0][human_key]])).shape == (1,)


def test_weight_decay_reaches_only_linear_and_convolution_weight_matrices():
    from trainer.model import CameraTokenPolicy, ModelConfig
    from trainer.train import parameter_groups

    model = CameraTokenPolicy(ModelConfig())
    decay, keep = parameter_groups(model, 0.05)
    assert decay["weight_decay"] == 0.05 and keep["weight_decay"] == 0.0
    names = {id(p): n for n, p in model.named_parameters()}
    decayed = {names[id(p)] for p in decay["params"]}
    kept = {names[id(p)] for p in keep["params"]}
    assert decayed | kept == set(names.values()) and not decayed & kept
    assert "state_projection.weight" in decayed and "image_encoder.stem.0.weight" in decayed
    assert "prefix.0.attn.q.weight" in decayed and "action_out.weight" in decayed
    for name in (
        "text_embedding.weight",
        "view_embedding",
        "action_position",
        "image_encoder.position",
        "subtask_query",
        "prefix.0.norm.weight",
        "prefix.0.norm.bias",
        "action_out.bias",
    ):
        assert name in kept, name


def test_fast_loader_gives_lerobots_items_and_samples_on_every_source_at_episode_edges(mixture):
    shards = mixture.manifest["shards"]
    normalization = mixture.normalization({s["source"] for s in shards})
    fast = MixtureDataset(mixture, shards, normalization, SampleSettings(image_size=16), loader="fast")
    reference = MixtureDataset(mixture, shards, normalization, SampleSettings(image_size=16), loader="lerobot")
    assert {s["source"] for s in shards} == {"amp", "agibot", "robocoin", "egoverse", "egolive"}
    for i, shard in enumerate(shards):
        start, length = fast.episode_start(i, 0)
        assert (start, length) == reference.episode_start(i, 0)
        padded = 0
        for frame in (start, start + 1, start + length // 2, start + length - 2, start + length - 1):
            a, b = fast.item(i, frame), reference.item(i, frame)
            assert set(a) <= set(b)  # LeRobot's item has every column; the fast one what a sample uses
            for key, value in a.items():
                if key == "task":
                    assert value == b[key]
                    continue
                assert np.asarray(value).shape == np.asarray(b[key]).shape, (shard["name"], frame, key)
                np.testing.assert_array_equal(np.asarray(value), np.asarray(b[key]), err_msg=f"{shard['name']} {key}")
            padded += int(a["action_is_pad"].sum() + a[f"{mixture.history_key}_is_pad"].sum())
            sa, sb = fast[(i, frame)], reference[(i, frame)]
            for key in sb:
                assert torch.equal(sa[key], sb[key]), (shard["name"], frame, key)
        assert padded > 0, shard["name"]  # the episode edges were exercised


def test_accumulated_micro_batches_give_the_mean_gradient_and_bf16_autocast_stays_close():
    from trainer.train import accumulated_step, autocast_dtype, noise_generator

    assert autocast_dtype("auto", torch.device("cuda")) is torch.bfloat16  # GPU runs use bf16 by default
    assert autocast_dtype("auto", torch.device("cpu")) is None and autocast_dtype("fp32", torch.device("cuda")) is None
    config = ModelConfig(**TINY, subtask_vocab=("a", "b", "c"))
    model = build_model(config, seed=0)
    micro = [synthetic_batch(config, batch=4, seed=s) for s in (1, 2)]
    preset = PRESETS["mid"]

    def grads_of(batches, seeds):
        model.zero_grad(set_to_none=True)
        terms = accumulated_step(model, batches, preset, [noise_generator(0, s) for s in seeds])
        return terms, {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}

    together_terms, together = grads_of(micro, [10, 11])
    one = [grads_of([b], [s]) for b, s in zip(micro, [10, 11], strict=True)]
    assert set(together) == set(one[0][1])
    for name, grad in together.items():
        torch.testing.assert_close(grad, (one[0][1][name] + one[1][1][name]) / 2, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(together_terms["total"], (one[0][0]["total"] + one[1][0]["total"]) / 2)

    model.zero_grad(set_to_none=True)
    bf16 = accumulated_step(model, micro, preset, [noise_generator(0, s) for s in (10, 11)], torch.bfloat16)
    assert torch.isfinite(bf16["total"]) and abs(float(bf16["total"]) - float(together_terms["total"])) < 0.05 * float(
        together_terms["total"]
    )


DDP_DRIVER = """
import os, sys, torch
import trainer.train as tt
from trainer.config import ModelConfig, TrainOptions

mixture, out, tiny = sys.argv[1], sys.argv[2], eval(sys.argv[3])
models, seen = [], []
build, step = tt.build_model, tt.accumulated_step
def recording_build(config, seed):
    models.append(build(config, seed))
    return models[-1]
def recording_step(model, micro, preset, generators, dtype=None):
    seen.append([(int(b["human"].sum()), len(b["human"]), float(b["state"].sum())) for b in micro])
    return step(model, micro, preset, generators, dtype)
tt.build_model, tt.accumulated_step = recording_build, recording_step
options = TrainOptions(mixture=mixture, preset="mid", steps=2, batch_size=4, accumulate=2, workers=0,
                       save_every=1, threads=1, model=ModelConfig(**tiny))
tt.train(options, out, progress=False)
torch.save({"model": models[0].state_dict(), "seen": seen}, os.path.join(out, f"rank{os.environ['RANK']}.pt"))
"""


def test_torchrun_on_two_gloo_processes_keeps_each_ranks_batches_one_to_one_and_the_weights_equal(mixture, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    driver = tmp_path / "driver.py"
    driver.write_text(DDP_DRIVER)
    out = tmp_path / "ddp"
    torchrun = Path(sys.executable).with_name("torchrun")
    repo = Path(__file__).resolve().parents[2]
    env = {**__import__("os").environ, "PYTHONPATH": str(repo), "OMP_NUM_THREADS": "1", "TMPDIR": str(tmp_path)}
    args = [
        str(torchrun),
        "--standalone",
        "--nproc-per-node",
        "2",
        str(driver),
        str(mixture.root),
        str(out),
        repr(TINY),
    ]
    done = subprocess.run(args, cwd=repo, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-3000:]

    ranks = [torch.load(out / f"rank{r}.pt", weights_only=True) for r in (0, 1)]
    for name, weight in ranks[0]["model"].items():
        assert torch.equal(weight, ranks[1]["model"][name]), name  # one model, two replicas
    ckpt = load_checkpoint(out)
    assert ckpt["step"] == 2 and sorted(p.name for p in out.iterdir() if p.suffix == ".pt") == ["rank0.pt", "rank1.pt"]
    for name, weight in ckpt["model"].items():
        assert torch.equal(weight, ranks[0]["model"][name])  # rank 0 saved what both hold
    fresh = build_model(ModelConfig.from_dict(ckpt["options"]["model"]), seed=0).state_dict()
    assert any(not torch.equal(fresh[n], w) for n, w in ckpt["model"].items())  # and it trained

    for r in ranks:  # 2 steps × 2 micro-batches of 4, each exactly 2 human + 2 robot
        assert [(h, n) for step in r["seen"] for h, n, _ in step] == [(2, 4)] * 4
    sums = [[s for step in r["seen"] for _, _, s in step] for r in ranks]
    assert all(a != b for a, b in zip(*sums, strict=True))  # the ranks drew different samples
    rows = metrics(out)
    assert [row["human_per_rank"] for row in rows] == [[4, 4], [4, 4]]
    assert [row["robot_per_rank"] for row in rows] == [[4, 4], [4, 4]]
    assert json.loads((out / "config.json").read_text())["batch_per_step"] == 16
