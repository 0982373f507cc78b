"""`activescale train`: the optimisation loop, checkpoints, resume, metrics and the loss curve.

Run folder:

    OUT/config.json            options, model config, preset, shards (for people; checkpoints are the truth)
    OUT/metrics.jsonl          one line per step: step, lr, grad_norm, every loss term and the total
    OUT/loss_curve.png         written at the end
    OUT/checkpoints/step-NNNNNNN.pt   model, optimizer, step, RNG states, configs, normalization

Determinism: the model is initialised from `seed`; batch `s` and its flow noise come from generators
seeded by (seed, s), so a run resumed from step s computes exactly the losses the uninterrupted run
computed from step s on. The global torch RNG state is saved too (for anything else that draws).
"""

import contextlib
import json
import math
import os
import time
from collections.abc import Callable, Collection, Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import torch

from trainer.checkpoint import CHECKPOINT_FORMAT, initialised_model, load_checkpoint, resumed_options
from trainer.config import ModelConfig, SampleSettings, TrainerError, TrainOptions
from trainer.data import (
    BalancedBatches,
    Mixture,
    MixtureDataset,
    Schedule,
    collate,
    derived_seed,
    select_shards,
    subtask_vocabulary,
)
from trainer.model import CameraTokenPolicy
from trainer.objective import PRESETS, Preset, loss_terms
from trainer.plot import write_loss_curve

Log = Callable[[str], None]  # where notes go (print; rank > 0: nowhere)
NOISE_STREAM = 1000  # seed-sequence tag of the flow-noise stream (data streams use 0, 1, 2 …)


@dataclass
class TrainResult:
    step: int
    losses: dict[str, float]
    checkpoint: Path | None
    metrics: Path
    loss_curve: Path | None


def preset_of(name: str) -> Preset:
    if name not in PRESETS:
        raise TrainerError(f"unknown preset {name!r}; choose one of {sorted(PRESETS)}")
    return PRESETS[name]


def device_of(name: str) -> torch.device:
    if name == "cuda" and not torch.cuda.is_available():
        raise TrainerError("--device cuda: torch sees no CUDA device (torch.cuda.is_available() is False)")
    if name not in ("cpu", "cuda"):
        raise TrainerError(f"--device must be cpu or cuda, got {name!r}")
    return torch.device(name)


def build_model(config: ModelConfig, seed: int) -> CameraTokenPolicy:
    torch.manual_seed(seed)
    return CameraTokenPolicy(config)


def learning_rate(options: TrainOptions, step: int) -> float:
    """Linear warm-up, then cosine decay to 10 % of `lr` at the schedule's horizon (the last step, or
    a resumed run's original last step), and 10 % after it; a function of the step only."""
    horizon = options.horizon
    warmup = options.warmup if options.warmup is not None else min(500, horizon // 20)
    if step < warmup:
        return options.lr * (step + 1) / warmup
    progress = (step - warmup) / max(1, horizon - warmup)
    return options.lr * (0.1 + 0.9 * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress))))


def noise_generator(seed: int, micro_index: int) -> torch.Generator:
    """The flow noise of one micro-batch (`Schedule.micro_index`; the step itself on one process)."""
    return torch.Generator().manual_seed(derived_seed(seed, micro_index, NOISE_STREAM))


def to_device(batch: dict[str, torch.Tensor], device: torch.device) -> dict[str, torch.Tensor]:
    return {k: v.to(device, non_blocking=True) for k, v in batch.items()}


def _check_window(model_config: ModelConfig, mixture: Mixture, what: str) -> None:
    w = mixture.window
    if (model_config.history, model_config.chunk_length) != (len(w.history_offsets), w.chunk_length):
        raise TrainerError(
            f"{what} was built for {model_config.history} history frames and {model_config.chunk_length}-step chunks; "
            f"{mixture.root / 'mixture.json'} has {len(w.history_offsets)} and {w.chunk_length}"
        )


def parameter_groups(model: torch.nn.Module, weight_decay: float) -> list[dict]:
    """AdamW groups: decay on the weight matrices of linear and convolution layers only. Biases, norm
    scales, embedding tables and learned tokens (positions, view and history embeddings, camera and
    subtask queries) are not shrunk towards zero, as in the transformer recipes the paper builds on."""
    matrices = {
        id(m.weight) for m in model.modules() if isinstance(m, (torch.nn.Linear, torch.nn.Conv1d, torch.nn.Conv2d))
    }
    decay, keep = [], []
    for _, param in model.named_parameters():
        if param.requires_grad:
            (decay if id(param) in matrices else keep).append(param)
    return [{"params": decay, "weight_decay": weight_decay}, {"params": keep, "weight_decay": 0.0}]


@dataclass(frozen=True)
class Ranks:
    """Where this process sits in a data-parallel run: `torchrun` sets WORLD_SIZE, RANK and LOCAL_RANK;
    without them the run is one process (world 1)."""

    world: int = 1
    rank: int = 0
    local_rank: int = 0

    @classmethod
    def from_env(cls) -> "Ranks":
        env = os.environ
        return cls(int(env.get("WORLD_SIZE", 1)), int(env.get("RANK", 0)), int(env.get("LOCAL_RANK", 0)))

    @property
    def main(self) -> bool:
        return self.rank == 0


def autocast_dtype(precision: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype of `--precision` on a device (None: plain fp32)."""
    if precision == "bf16" or (precision == "auto" and device.type == "cuda"):
        return torch.bfloat16
    return None


def accumulated_step(
    model: torch.nn.Module,
    micro_batches: list[dict[str, torch.Tensor]],
    preset: Preset,
    generators: list[torch.Generator],
    dtype: torch.dtype | None = None,
) -> dict[str, torch.Tensor]:
    """Forward and backward over the micro-batches of one optimizer step, each loss scaled by 1/N so
    the gradients are their mean; a DDP model syncs gradients on the last micro-batch only. Returns
    the loss terms averaged over the micro-batches (detached)."""
    sums: dict[str, torch.Tensor] = {}
    n = len(micro_batches)
    device_type = micro_batches[0]["action"].device.type
    for k, (batch, generator) in enumerate(zip(micro_batches, generators, strict=True)):
        last = k == n - 1
        sync = contextlib.nullcontext() if last or not hasattr(model, "no_sync") else model.no_sync()
        with sync:
            with torch.autocast(device_type, dtype=dtype or torch.float32, enabled=dtype is not None):
                terms = loss_terms(model, batch, preset, generator=generator)
            (terms["total"].float() / n).backward()
        for name, value in terms.items():
            sums[name] = sums.get(name, 0.0) + value.detach().float() / n
    return sums


def replica_checksums(model: torch.nn.Module) -> torch.Tensor:
    """`[P, 2]` float64 sum and sum of squares of every parameter: equal on every rank of a healthy
    data-parallel run (DDP starts from rank 0's weights and averages every gradient)."""
    return torch.stack(
        [torch.stack([p.detach().double().sum(), p.detach().double().square().sum()]) for p in model.parameters()]
    ).cpu()


def train(
    options: TrainOptions,
    out: str | Path,
    resume: str | Path | None = None,
    progress: bool = True,
    log: Log = print,
    given: Collection[str] | None = None,
) -> TrainResult:
    """Train (or, with `resume`, continue) a run in `out`. `resume` is a checkpoint, a run folder, or
    "latest" for the newest checkpoint under `out`. A resumed run keeps the checkpoint's options except
    mixture, steps, device, workers, threads, loader and save_every; `given` names the options (and
    model fields) the caller chose (the command line's flags; None: all), and any of them that differs
    from the checkpoint's is refused (`trainer.checkpoint.resumed_options`). With --init, the same for
    the model fields against the checkpoint's architecture.

    Under `torchrun` every rank runs this: each draws its own micro-batches (human:robot exactly as on
    one process), DDP averages the gradients, and rank 0 alone writes metrics and checkpoints."""
    ranks = Ranks.from_env()
    started_group = ranks.world > 1 and not torch.distributed.is_initialized()
    if started_group:
        if options.device == "cuda":
            torch.cuda.set_device(ranks.local_rank)
        torch.distributed.init_process_group(process_group_backend(options.device))
    try:
        return _train(options, out, resume, progress and ranks.main, log if ranks.main else _quiet, ranks, given)
    finally:
        if started_group:
            torch.distributed.destroy_process_group()


def process_group_backend(device_type: str) -> str:
    """The backends of a run's process group. NCCL serves only CUDA tensors, so a CUDA run's group also
    has gloo for the CPU: a count or checksum that reaches a collective on the CPU is served there
    (the collectives below move theirs to the training device anyway)."""
    return "cpu:gloo,cuda:nccl" if device_type == "cuda" else "gloo"


def gather_rows(tensor: torch.Tensor, device: torch.device) -> torch.Tensor:
    """Every rank's `tensor`, stacked `[R, …]` on the CPU; gathered on `device`, the training device,
    which the process group serves whatever its backends."""
    local = tensor.to(device)
    gathered = [torch.empty_like(local) for _ in range(torch.distributed.get_world_size())]
    torch.distributed.all_gather(gathered, local)
    return torch.stack(gathered).cpu()


def _quiet(*_args: object, **_kwargs: object) -> None:
    return None


@dataclass
class _Run:
    """One run as the loop advances it and a checkpoint saves it (on this rank)."""

    options: TrainOptions
    preset: Preset
    out: Path
    ranks: Ranks
    device: torch.device
    dtype: torch.dtype | None  # autocast dtype (None: plain fp32)
    mixture: Mixture
    shards: list[dict]
    model: CameraTokenPolicy
    trained: torch.nn.Module  # the model, or its DistributedDataParallel wrapper
    optimizer: torch.optim.Optimizer
    settings: SampleSettings
    normalization: dict[str, dict]
    step: int = 0
    last: dict[str, float] = field(default_factory=dict)  # the loss terms of `step`
    checkpoint: Path | None = None  # what holds the current step

    @property
    def checkpoints(self) -> Path:
        return self.out / "checkpoints"

    @property
    def metrics_path(self) -> Path:
        return self.out / "metrics.jsonl"


def _train(
    options: TrainOptions,
    out: str | Path,
    resume: str | Path | None,
    progress: bool,
    log: Log,
    ranks: Ranks,
    given: Collection[str] | None,
) -> TrainResult:
    run = _setup(options, Path(out), resume, log, ranks, given)
    dataset, batches = _data(run, log)
    if ranks.main:
        run.out.mkdir(parents=True, exist_ok=True)
        _keep_metrics_until(run.metrics_path, run.step)
        _write_run_info(run, batches)
    schedule = Schedule(run.options.accumulate, ranks.world, ranks.rank)
    _loop(run, _data_loader(run, dataset, batches, schedule), schedule, progress)
    curve = None
    if ranks.main:
        rows = [json.loads(line) for line in run.metrics_path.read_text().splitlines() if line.strip()]
        curve = write_loss_curve(rows, [*run.preset.terms, "total"], run.out / "loss_curve.png") if rows else None
    return TrainResult(run.step, run.last, run.checkpoint, run.metrics_path, curve)


def _setup(
    options: TrainOptions, out: Path, resume: str | Path | None, log: Log, ranks: Ranks, given: Collection[str] | None
) -> _Run:
    """The run to continue or start: its options (a checkpoint's when resuming), mixture, model,
    optimizer and restored state."""
    state = None
    if resume is None and any((out / "checkpoints").glob("step-*.pt")):
        raise TrainerError(
            f"{out} already holds a run ({out / 'checkpoints'}); pass --resume to continue it, or choose another --out"
        )
    if resume is not None:
        state = load_checkpoint(out if resume == "latest" else resume)
        options = resumed_options(options, state, given)
    preset = preset_of(options.preset)
    device = device_of(options.device)
    if device.type == "cuda" and ranks.world > 1:
        device = torch.device("cuda", ranks.local_rank)
    if options.threads:
        torch.set_num_threads(options.threads)
    mixture = Mixture.load(options.mixture)
    shards = select_shards(mixture, preset.sources, preset.groups, preset.name)
    options, init = _architecture(options, mixture, shards, state, log, given)
    _check_window(options.model, mixture, state["path"] if state else init["path"] if init else "the model")
    model = build_model(options.model, options.seed)
    if init is not None:
        model.load_state_dict(init["model"])
    model.to(device)
    optimizer = torch.optim.AdamW(parameter_groups(model, options.weight_decay), lr=options.lr)
    settings = SampleSettings.of(options.model, options.norm)
    normalization = mixture.normalization({s["source"] for s in shards})
    dtype = autocast_dtype(options.precision, device)
    run = _Run(
        options, preset, out, ranks, device, dtype, mixture, shards, model, model, optimizer, settings, normalization
    )
    if state is not None:
        _restore(run, state)
        log(_resume_note(state["path"], run.step, options))
    elif init is not None:
        log(f"initialised from {init['path']} (step {init['step']}, preset {init['options']['preset']})")
    if ranks.world > 1:
        # Some parameters get no gradient in some steps (the subtask head in `post`, absent-view tokens).
        run.trained = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None, find_unused_parameters=True
        )
    return run


def _architecture(
    options: TrainOptions,
    mixture: Mixture,
    shards: list[dict],
    state: dict | None,
    log: Log,
    given: Collection[str] | None,
) -> tuple[TrainOptions, dict | None]:
    """The options with the model to build (a resumed run's, --init's, or one shaped by the mixture's
    window and subtasks), and the --init checkpoint when it is used."""
    if state is not None:
        if options.init:
            log(
                f"--init {options.init} ignored: resuming {state['path']} (its weights already hold the initialisation)"
            )
        return options, None
    if options.init:
        init = load_checkpoint(options.init)
        return replace(options, model=initialised_model(options, init, given)), init
    model = replace(
        options.model,
        history=len(mixture.window.history_offsets),
        chunk_length=mixture.window.chunk_length,
        subtask_vocab=subtask_vocabulary(mixture, shards),
    )
    return replace(options, model=model), None


def _restore(run: _Run, state: dict) -> None:
    """A resumed run's weights, optimizer, step, last losses and RNG states from its checkpoint."""
    run.model.load_state_dict(state["model"])
    try:
        run.optimizer.load_state_dict(state["optimizer"])
    except (ValueError, KeyError, TypeError, RuntimeError) as exc:  # groups changed (weight decay split) or damaged
        raise TrainerError(
            f"{state['path']}: its optimizer state does not match this trainer's parameter groups ({exc}); "
            "start a new run from its weights instead of resuming"
        ) from exc
    run.step = int(state["step"])
    run.last = dict(state["losses"])
    run.checkpoint = Path(state["path"])
    torch.set_rng_state(state["rng"]["torch"])
    if run.device.type == "cuda" and state["rng"].get("cuda"):
        torch.cuda.set_rng_state_all(state["rng"]["cuda"])


def _data(run: _Run, log: Log) -> tuple[MixtureDataset, BalancedBatches]:
    """The run's samples, and its batches: the preset's groups in the mixture's weights, clips by
    priority where asked."""
    dataset = MixtureDataset(
        run.mixture, run.shards, run.normalization, run.settings, run.options.model.subtask_vocab, run.options.loader
    )
    group_weights = run.mixture.manifest.get("group_weights", {})
    weights = {g: w for g, w in group_weights.items() if g in run.preset.groups} or None
    options = run.options
    batches = BalancedBatches(run.shards, options.batch_size, options.seed, weights, options.priority_weighting)
    if batches.weighted:
        weighted = ", ".join(batches.weighted)
        log(f"drawing clips by curation priority within {weighted} (--priority-weighting off: uniform frames)")
    if batches.left_out:
        log(f"never drawn, every clip of curation priority 0: {', '.join(batches.left_out)}")
    return dataset, batches


def _write_run_info(run: _Run, batches: BalancedBatches) -> None:
    """OUT/config.json: what the run is, for people (the checkpoints are the truth)."""
    options = run.options
    run_info = {
        "options": options.to_dict(),
        "preset": asdict(run.preset),
        "shards": [s["name"] for s in run.shards],
        "mixture": str(run.mixture.root / "mixture.json"),
        "ranks": run.ranks.world,
        "batch_per_step": options.batch_size * options.accumulate * run.ranks.world,
        "priority_weighted_shards": batches.weighted,
        "autocast": str(run.dtype).removeprefix("torch.") if run.dtype else "none (fp32)",
    }
    (run.out / "config.json").write_text(json.dumps(run_info, indent=2))


def _data_loader(
    run: _Run, dataset: MixtureDataset, batches: BalancedBatches, schedule: Schedule
) -> torch.utils.data.DataLoader:
    options = run.options
    return torch.utils.data.DataLoader(
        dataset,
        batch_sampler=batches.steps(run.step, options.steps, schedule),
        num_workers=options.workers,
        collate_fn=collate,
        pin_memory=run.device.type == "cuda",
        # Workers keep their open shards and videos for the whole run (one iterator per run, and no
        # re-spawn if a caller iterates again); a few batches ahead hide a slow sample.
        persistent_workers=options.workers > 0,
        prefetch_factor=4 if options.workers > 0 else None,
    )


def _loop(run: _Run, loader: torch.utils.data.DataLoader, schedule: Schedule, progress: bool) -> None:
    """Steps until `options.steps`: one metrics line each (rank 0), a checkpoint every `save_every`."""
    from tqdm import tqdm

    options = run.options
    run.model.train()
    started = time.perf_counter()
    bar = tqdm(
        total=options.steps,
        initial=run.step,
        desc=f"train {run.preset.name}",
        unit="step",
        disable=not progress,
        dynamic_ncols=True,
    )
    metrics = run.metrics_path.open("a") if run.ranks.main else contextlib.nullcontext()
    with metrics:
        stream = iter(loader)
        while run.step < options.steps:
            row = _step(run, stream, schedule, started)
            if run.ranks.main:
                metrics.write(json.dumps(row) + "\n")
                metrics.flush()
            bar.set_postfix({k: f"{v:.3f}" for k, v in run.last.items()}, refresh=False)
            bar.update(1)
            if run.step % options.save_every == 0 or run.step == options.steps:
                run.checkpoint = save_checkpoint(run)
    bar.close()


def _step(run: _Run, stream: Iterator[dict[str, torch.Tensor]], schedule: Schedule, started: float) -> dict:
    """One optimizer step over `accumulate` micro-batches; its metrics row (`seconds` since `started`)."""
    options = run.options
    waited = time.perf_counter()
    micro = [next(stream) for _ in range(options.accumulate)]  # the time spent here is waiting on data
    data_wait = time.perf_counter() - waited
    step_started = time.perf_counter()
    micro = [to_device(b, run.device) for b in micro]
    lr = learning_rate(options, run.step)
    for group in run.optimizer.param_groups:
        group["lr"] = lr
    run.optimizer.zero_grad(set_to_none=True)
    generators = [noise_generator(options.seed, schedule.micro_index(run.step, k)) for k in range(len(micro))]
    terms = accumulated_step(run.trained, micro, run.preset, generators, run.dtype)
    composition = torch.tensor(
        [sum(int(b["human"].sum()) for b in micro), sum(int((~b["human"]).sum()) for b in micro)]
    )
    terms, composition = _across_ranks(run, terms, composition)
    if not torch.isfinite(terms["total"]):
        raise TrainerError(
            f"step {run.step + 1}: loss is not finite "
            f"({ {k: round(float(v), 4) for k, v in terms.items()} }); "
            "check the mixture's statistics"
        )
    grad_norm = torch.nn.utils.clip_grad_norm_(run.model.parameters(), options.grad_clip)
    run.optimizer.step()
    run.step += 1
    run.last = {k: float(v) for k, v in terms.items()}
    return {
        "step": run.step,
        "lr": lr,
        "grad_norm": float(grad_norm),
        **run.last,
        "seconds": round(time.perf_counter() - started, 3),
        "data_wait_s": round(data_wait, 5),
        "compute_s": round(time.perf_counter() - step_started, 5),
        "human_per_rank": composition[:, 0].tolist(),  # samples of this step, rank by rank
        "robot_per_rank": composition[:, 1].tolist(),
    }


def _across_ranks(
    run: _Run, terms: dict[str, torch.Tensor], composition: torch.Tensor
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """The loss terms averaged over the ranks, and every rank's (human, robot) sample counts `[R, 2]`."""
    if run.ranks.world == 1:
        return terms, composition[None]
    names = sorted(terms)
    packed = torch.stack([terms[k] for k in names]).to(run.device)
    torch.distributed.all_reduce(packed)
    averaged = dict(zip(names, (packed / run.ranks.world).cpu(), strict=True))
    return averaged, gather_rows(composition, run.device)


def save_checkpoint(run: _Run) -> Path | None:
    """OUT/checkpoints/step-N.pt (rank 0; None on the others), after checking that every rank holds
    the same weights. Written whole, then renamed."""
    agree = replica_checksums(run.model)
    if run.ranks.world > 1:  # every rank must hold rank 0's weights, or the run is not data-parallel
        gathered = gather_rows(agree, run.device)
        if not all(torch.equal(g, gathered[0]) for g in gathered):
            raise TrainerError(f"step {run.step}: the ranks' weights differ; data-parallel replicas diverged")
    if not run.ranks.main:
        return None
    cuda = torch.cuda.get_rng_state_all() if run.device.type == "cuda" else []
    payload = {
        "format": CHECKPOINT_FORMAT,
        "step": run.step,
        "options": run.options.to_dict(),
        "model": run.model.state_dict(),
        "optimizer": run.optimizer.state_dict(),
        "rng": {"torch": torch.get_rng_state(), "cuda": cuda},
        "sample_settings": asdict(run.settings),
        "normalization": run.normalization,
        "window": run.mixture.manifest["window"],
        "losses": run.last,
    }
    run.checkpoints.mkdir(parents=True, exist_ok=True)
    path = run.checkpoints / f"step-{run.step:07d}.pt"
    tmp = path.with_suffix(".pt.tmp")
    torch.save(payload, tmp)
    os.replace(tmp, path)  # a crash mid-write never leaves a half checkpoint under the final name
    return path


def _resume_note(path: str, step: int, options: TrainOptions) -> str:
    """What a resumed run continues with (its checkpoint's settings), and past the horizon, at what rate."""
    note = (
        f"resuming {path} at step {step} with its own settings: batch {options.batch_size} x {options.accumulate}, "
        f"lr {options.lr:g}, precision {options.precision}, schedule to step {options.horizon}"
    )
    if options.steps > options.horizon:
        note += f"; steps {options.horizon + 1}-{options.steps} go on at its final rate {0.1 * options.lr:g}"
    return note


def _keep_metrics_until(path: Path, step: int) -> None:
    """Drop metrics lines after `step` (a run resumed from an earlier checkpoint recomputes them)."""
    if not path.exists():
        return
    lines = [line for line in path.read_text().splitlines() if line.strip() and json.loads(line)["step"] <= step]
    path.write_text("".join(line + "\n" for line in lines))
