"""`activescale infer`: one action chunk for a frame of an episode, and action-generation throughput.

The sample is built exactly as in training (same `MixtureDataset`, normalization from the checkpoint).
The predicted chunk is de-normalized with the source's action statistics and put in the source's own
frame: robot chunks are in their robot frame already; human chunks are predicted in the window's
anchor camera frame and mapped back to the recording's world frame with the anchor's pose
(T_W_X = T_W_anchor · T_anchor_X, `transforms.window.reanchor_vectors` with the inverse anchor).

The chunk is conditioned on `subtask` when one is given; else, for a human frame, on the subtask the
model's subtask head predicts (the hierarchy's high level, which human subtasks train; the recorded
subtask is reported beside it); else — a robot frame, or a model whose mixture had no subtasks — on
exactly what training conditioned the frame on: its recorded subtask, or the episode task where it
has none. Dimensions the source has no supervision for (human grippers) come out null, with
`action_mask` False.

Throughput is the paper's metric (OpenVLA-OFT's): actions generated per second, i.e. chunk length ×
chunks / wall time of the subtask prediction and `generate` (prefix encoding + flow integration,
batch 1, no data loading), after warm-up, with the device synchronised.
"""

import time
from dataclasses import dataclass
from typing import TypedDict

import numpy as np
import torch

import schemas
from trainer.config import InferOptions
from trainer.data import Mixture, MixtureDataset, SampleSettings, TrainerError, collate, hash_words
from trainer.model import CameraTokenPolicy, ModelConfig
from trainer.train import device_of, load_checkpoint, to_device
from transforms import se3
from transforms.normalize import unnormalize
from transforms.window import POSE_BLOCKS, reanchor_vectors

WARMUP_CHUNKS = 2


class InferResult(TypedDict):
    """What `infer` returns (and `activescale infer --out` writes as JSON)."""

    checkpoint: str
    checkpoint_step: int
    preset: str
    episode: str
    shard: str
    source: str
    group: str
    frame: int
    episode_frames: int
    fps: int
    reference_frame: str  # the frame the chunk's poses are in, in words
    predicted_subtask: str | None
    recorded_subtask: str | None
    conditioned_on: str  # the subtask text the chunk was generated for
    conditioning: str  # where that text comes from
    names: list[str]  # the 23 state/action dimensions
    supervised_dims: list[int]
    action: list[list[float | None]]  # [K, 23], de-normalized, in `reference_frame`; None: not supervised
    action_mask: list[list[bool]]
    recorded_action: list[list[float | None]]
    mean_abs_error: float | None
    device: str
    flow_steps: int
    chunks_timed: int
    seconds: float
    chunk_latency_ms: float
    actions_per_second: float


def to_source_frame(
    chunk: np.ndarray,
    stats: dict,
    norm: str,
    anchor_pose: np.ndarray | None,
    mask: np.ndarray | None = None,
    state: np.ndarray | None = None,
    state_mask: np.ndarray | None = None,
) -> np.ndarray:
    """A normalized `[K, 23]` chunk → de-normalized, unit quaternions sign-continuous along the chunk
    (from `state`'s, the de-normalized state it was predicted from, where given), grippers within
    [0, 1], and (human) world-frame poses. Only the source's supervised dimensions (and `mask`, if
    given) are mapped between frames."""
    action = unnormalize(chunk, stats, norm)
    supervised = np.asarray(stats["count"]) > 0
    valid = np.broadcast_to(supervised, action.shape) if mask is None else mask & supervised
    for block in POSE_BLOCKS:
        if supervised[block].all():
            q = slice(block.start + 3, block.stop)
            quat = action[:, q] / np.maximum(np.linalg.norm(action[:, q], axis=-1, keepdims=True), 1e-9)
            has_state = state is not None and (state_mask is None or bool(state_mask[block].all()))
            reference = state[None, q] if has_state else None
            action[:, q] = se3.continuous_sequences(
                quat[None], valid[None, :, block].all(axis=-1), reference, np.ones(1, dtype=bool)
            )[0]
    grippers = [schemas.LEFT_GRIPPER, schemas.RIGHT_GRIPPER]
    action[:, grippers] = np.clip(action[:, grippers], 0.0, 1.0)  # an opening fraction, whatever the flow gave
    if anchor_pose is not None:
        action = reanchor_vectors(action, valid, se3.invert_poses(anchor_pose))
    return action


@dataclass
class _Frame:
    """The frame a chunk is generated for: its sample as training builds it, and where it comes from."""

    shard: dict
    source: str
    stats: dict  # the source's normalization statistics (the checkpoint's)
    frame: int
    length: int  # frames of the episode
    sample: dict
    recorded_subtask: str | None
    training_source: str  # what training conditioned the frame on, and where that comes from
    training_text: str


def _load_model(ckpt: dict, dev: torch.device) -> tuple[CameraTokenPolicy, ModelConfig]:
    model_config = ModelConfig.from_dict(ckpt["options"]["model"])
    model = CameraTokenPolicy(model_config)
    model.load_state_dict(ckpt["model"])
    model.to(dev).eval()
    return model, model_config


def _frame(ckpt: dict, options: InferOptions, settings: SampleSettings, vocab: tuple[str, ...]) -> _Frame:
    """The sample of `options.frame` (default: the first with a full history) of the episode."""
    mixture = Mixture.load(options.mixture)
    shard, episode_index = mixture.shard_of_episode(options.episode)
    source = shard["source"]
    normalization = ckpt["normalization"]
    stats = normalization[source] if source in normalization else mixture.normalization([source])[source]
    dataset = MixtureDataset(mixture, [shard], {source: stats}, settings, vocab)
    start, length = dataset.episode_start(0, episode_index)
    frame = options.frame
    if frame is None:
        frame = min(-min(mixture.window.history_offsets), length - 1)  # the first frame with a full history
    if not 0 <= frame < length:
        raise TrainerError(f"--frame {frame} is outside episode {options.episode} (frames 0 … {length - 1})")
    sample = dataset[(0, start + frame)]
    recorded_subtask = dataset.current_subtask(0, start + frame)
    training_source, training_text = dataset.conditioning(0, start + frame)
    return _Frame(shard, source, stats, frame, length, sample, recorded_subtask, training_source, training_text)


def _conditioned(
    model: CameraTokenPolicy, batch: dict, at: _Frame, subtask: str | None, settings: SampleSettings, dev
) -> tuple[dict, str | None, str, str]:
    """The batch with the subtask the chunk is generated for, the head's prediction, the text and
    where it comes from: `subtask` if given; for a human frame, the subtask head's prediction (the
    hierarchy's high level, trained on human subtasks); otherwise what training conditioned the
    frame on (its recorded subtask, else the task), i.e. the sample's own `subtask_text`."""
    index = model.predict_subtask(batch)
    predicted = model.config.subtask_vocab[int(index[0])] if index is not None else None
    if subtask is not None:
        text, source = subtask, "--subtask"
    elif bool(at.sample["human"]) and predicted is not None:
        text, source = predicted, "predicted subtask"
    else:
        return batch, predicted, at.training_text, at.training_source
    words = hash_words(text, settings.text_length, settings.text_buckets)
    return {**batch, "subtask_text": torch.from_numpy(words)[None].to(dev)}, predicted, text, source


def _timed(generate, repeats: int, dev: torch.device) -> float:
    """Seconds of `repeats` calls of `generate` after the warm-up ones, with the device synchronised."""

    def sync() -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    for _ in range(WARMUP_CHUNKS):
        generate()
    sync()
    t0 = time.perf_counter()
    for _ in range(repeats):
        generate()
    sync()
    return time.perf_counter() - t0


def _chunks(chunk: np.ndarray, at: _Frame, norm: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The predicted and the recorded chunk in the source's frame, and the recorded chunk's mask."""
    sample, stats = at.sample, at.stats
    anchor = sample["anchor_pose"].numpy().astype(np.float64) if bool(sample["reanchored"]) else None
    state = unnormalize(sample["state"].numpy().astype(np.float64), stats["state"], norm)
    action = to_source_frame(chunk, stats["action"], norm, anchor, state=state, state_mask=sample["state_mask"].numpy())
    recorded_mask = sample["action_mask"].numpy()
    recorded = to_source_frame(
        sample["action"].numpy().astype(np.float64), stats["action"], norm, anchor, recorded_mask
    )
    recorded[~recorded_mask] = np.nan
    return action, recorded, recorded_mask


def _reference_frame(at: _Frame) -> str:
    if not bool(at.sample["human"]):
        return f"{at.source}'s robot frame"
    if bool(at.sample["reanchored"]):
        return "the recording's world frame (predicted in the window's anchor camera frame, mapped back)"
    return "none: no history frame has a valid camera pose, so the pose dimensions carry no meaning"


def _rows(values: np.ndarray) -> list[list[float | None]]:
    return [[None if np.isnan(v) else float(v) for v in row] for row in values]


def infer(options: InferOptions) -> InferResult:
    """One chunk for a frame of an episode, in the source's frame, and the action-generation throughput."""
    if options.threads:
        torch.set_num_threads(options.threads)
    ckpt = load_checkpoint(options.checkpoint)
    dev = device_of(options.device)
    model, model_config = _load_model(ckpt, dev)
    settings = SampleSettings(**ckpt["sample_settings"])
    at = _frame(ckpt, options, settings, model_config.subtask_vocab)
    batch = to_device(collate([at.sample]), dev)
    generator = torch.Generator().manual_seed(options.seed)
    noise = torch.randn(1, model_config.chunk_length, model_config.action_dim, generator=generator)
    conditioned_batch, predicted_subtask, conditioned_on, conditioning = _conditioned(
        model, batch, at, options.subtask, settings, dev
    )
    chunk = model.generate(conditioned_batch, options.flow_steps, noise=noise)[0].float().cpu().numpy()
    action, recorded, recorded_mask = _chunks(chunk.astype(np.float64), at, settings.norm)

    def generate() -> None:
        model.generate(
            _conditioned(model, batch, at, options.subtask, settings, dev)[0], options.flow_steps, noise=noise
        )

    seconds = _timed(generate, options.repeats, dev)
    supervised = np.asarray(at.stats["action"]["count"]) > 0
    error = np.abs(action - recorded)[recorded_mask & supervised[None]]
    action[:, ~supervised] = np.nan  # no supervision for this source: no prediction (not 0, "closed")
    return InferResult(
        checkpoint=ckpt["path"],
        checkpoint_step=int(ckpt["step"]),
        preset=ckpt["options"]["preset"],
        episode=options.episode,
        shard=at.shard["name"],
        source=at.source,
        group=at.shard["group"],
        frame=int(at.frame),
        episode_frames=at.length,
        fps=at.shard["fps"],
        reference_frame=_reference_frame(at),
        predicted_subtask=predicted_subtask,
        recorded_subtask=at.recorded_subtask,
        conditioned_on=conditioned_on,
        conditioning=conditioning,
        names=list(schemas.STATE_NAMES),
        supervised_dims=[int(d) for d in np.flatnonzero(supervised)],
        action=_rows(action),
        action_mask=np.broadcast_to(supervised, action.shape).tolist(),  # False: masked, null in "action"
        recorded_action=_rows(recorded),
        mean_abs_error=float(error.mean()) if error.size else None,
        device=str(dev) if dev.type == "cpu" else f"{dev} ({torch.cuda.get_device_name(dev)})",
        flow_steps=options.flow_steps,
        chunks_timed=options.repeats,
        seconds=seconds,
        chunk_latency_ms=1000.0 * seconds / options.repeats,
        actions_per_second=options.repeats * model_config.chunk_length / seconds,
    )
