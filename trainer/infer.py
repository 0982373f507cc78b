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

import numpy as np
import torch

import schemas
from trainer.config import FLOW_STEPS, INFER_REPEATS
from trainer.data import Mixture, MixtureDataset, SampleSettings, TrainerError, collate, hash_words
from trainer.model import CameraTokenPolicy, ModelConfig
from trainer.train import device_of, load_checkpoint, to_device
from transforms import se3
from transforms.normalize import unnormalize
from transforms.window import POSE_BLOCKS, reanchor_vectors

WARMUP_CHUNKS = 2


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


def infer(
    checkpoint: str,
    mixture_path: str,
    episode: str,
    frame: int | None = None,
    device: str = "cpu",
    flow_steps: int = FLOW_STEPS,
    repeats: int = INFER_REPEATS,
    seed: int = 0,
    subtask: str | None = None,
) -> dict:
    ckpt = load_checkpoint(checkpoint)
    model_config = ModelConfig.from_dict(ckpt["options"]["model"])
    model = CameraTokenPolicy(model_config)
    model.load_state_dict(ckpt["model"])
    dev = device_of(device)
    model.to(dev).eval()

    mixture = Mixture.load(mixture_path)
    shard, episode_index = mixture.shard_of_episode(episode)
    source = shard["source"]
    normalization = ckpt["normalization"]
    stats = normalization[source] if source in normalization else mixture.normalization([source])[source]
    settings = SampleSettings(**ckpt["sample_settings"])
    dataset = MixtureDataset(mixture, [shard], {source: stats}, settings, model_config.subtask_vocab)
    start, length = dataset.episode_start(0, episode_index)
    if frame is None:
        frame = min(-min(mixture.window.history_offsets), length - 1)  # the first frame with a full history
    if not 0 <= frame < length:
        raise TrainerError(f"--frame {frame} is outside episode {episode} (frames 0 … {length - 1})")
    sample = dataset[(0, start + frame)]
    batch = to_device(collate([sample]), dev)
    recorded_subtask = dataset.current_subtask(0, start + frame)

    human = bool(sample["human"])
    training_source, training_text = dataset.conditioning(0, start + frame)

    def conditioned(batch: dict) -> tuple[dict, str | None, str, str]:
        """The batch with the subtask the chunk is generated for, the head's prediction, the text and
        where it comes from: `subtask` if given; for a human frame, the subtask head's prediction (the
        hierarchy's high level, trained on human subtasks); otherwise what training conditioned the
        frame on (its recorded subtask, else the task), i.e. the sample's own `subtask_text`."""
        index = model.predict_subtask(batch)
        predicted = model_config.subtask_vocab[int(index[0])] if index is not None else None
        if subtask is not None:
            text, source = subtask, "--subtask"
        elif human and predicted is not None:
            text, source = predicted, "predicted subtask"
        else:
            return batch, predicted, training_text, training_source
        words = hash_words(text, settings.text_length, settings.text_buckets)
        return {**batch, "subtask_text": torch.from_numpy(words)[None].to(dev)}, predicted, text, source

    generator = torch.Generator().manual_seed(seed)
    noise = torch.randn(1, model_config.chunk_length, model_config.action_dim, generator=generator)
    conditioned_batch, predicted_subtask, conditioned_on, conditioning = conditioned(batch)
    chunk = model.generate(conditioned_batch, flow_steps, noise=noise)[0].float().cpu().numpy().astype(np.float64)
    reanchored = bool(sample["reanchored"])
    anchor = sample["anchor_pose"].numpy().astype(np.float64) if reanchored else None
    state = unnormalize(sample["state"].numpy().astype(np.float64), stats["state"], settings.norm)
    action = to_source_frame(
        chunk, stats["action"], settings.norm, anchor, state=state, state_mask=sample["state_mask"].numpy()
    )
    recorded_mask = sample["action_mask"].numpy()
    recorded = to_source_frame(
        sample["action"].numpy().astype(np.float64), stats["action"], settings.norm, anchor, recorded_mask
    )
    recorded[~recorded_mask] = np.nan

    def sync() -> None:
        if dev.type == "cuda":
            torch.cuda.synchronize(dev)

    for _ in range(WARMUP_CHUNKS):
        model.generate(conditioned(batch)[0], flow_steps, noise=noise)
    sync()
    t0 = time.perf_counter()
    for _ in range(repeats):
        model.generate(conditioned(batch)[0], flow_steps, noise=noise)
    sync()
    seconds = time.perf_counter() - t0

    if not human:
        reference = f"{source}'s robot frame"
    elif reanchored:
        reference = "the recording's world frame (predicted in the window's anchor camera frame, mapped back)"
    else:
        reference = "none: no history frame has a valid camera pose, so the pose dimensions carry no meaning"
    supervised = np.asarray(stats["action"]["count"]) > 0
    error = np.abs(action - recorded)[recorded_mask & supervised[None]]
    action[:, ~supervised] = np.nan  # no supervision for this source: no prediction (not 0, "closed")
    return {
        "checkpoint": ckpt["path"],
        "checkpoint_step": int(ckpt["step"]),
        "preset": ckpt["options"]["preset"],
        "episode": episode,
        "shard": shard["name"],
        "source": source,
        "group": shard["group"],
        "frame": int(frame),
        "episode_frames": length,
        "fps": shard["fps"],
        "reference_frame": reference,
        "predicted_subtask": predicted_subtask,
        "recorded_subtask": recorded_subtask,
        "conditioned_on": conditioned_on,
        "conditioning": conditioning,
        "names": list(schemas.STATE_NAMES),
        "supervised_dims": [int(d) for d in np.flatnonzero(supervised)],
        "action": [[None if np.isnan(v) else float(v) for v in row] for row in action],
        "action_mask": np.broadcast_to(supervised, action.shape).tolist(),  # False: masked, null in "action"
        "recorded_action": [[None if np.isnan(v) else float(v) for v in row] for row in recorded],
        "mean_abs_error": float(error.mean()) if error.size else None,
        "device": str(dev) if dev.type == "cpu" else f"{dev} ({torch.cuda.get_device_name(dev)})",
        "flow_steps": flow_steps,
        "chunks_timed": repeats,
        "seconds": seconds,
        "chunk_latency_ms": 1000.0 * seconds / repeats,
        "actions_per_second": repeats * model_config.chunk_length / seconds,
    }
