"""A small camera-token policy with the recipe's structure (paper: Model Architecture, Camera Tokens).

Prefix (one transformer, block-causal over the history):

    [V(t−48), c1, V(t−32), c2, V(t−16), c3, V(t), c4, V_left(t), V_right(t), E(ℓ), E(s_t), q_subtask | E(ŝ)]

- V: patch tokens of the shared image encoder (one CNN for every view), plus a view embedding and,
  for history frames, a slot embedding.
- c_h: a learnable camera token after each history frame's tokens — `c_first` for the earliest valid
  frame (the window's anchor), `c_rest` for the others.
- Block h (frame h's tokens and c_h) attends to itself and to earlier history blocks only, so no camera
  token sees a future frame; wrist, language, state and the subtask query attend to every valid token.
  Padded history frames (outside the episode) are never attended to. An absent wrist view is one
  learned "absent view" token instead of its patches.
- E(ŝ): the words of the current subtask, in a last block of their own (π0.5's hierarchy): they
  attend to everything before them, and nothing before them attends to them, so the subtask query
  (and every other head) cannot read the answer. In training they hold the ground-truth subtask of
  the sample (the episode task where it has none); at inference, for a human frame, the subtask
  head's prediction (a robot frame keeps what training gave it: `trainer.infer`).
- Camera head: linear projector + MLP on each camera token → 9-D pose (xyz, xyzw, fov_y, fov_x).
- Subtask head: the subtask query token → logits over the mixture's subtask vocabulary (stands in for
  the VLM's next-token subtask loss).

Action expert: a separate transformer over the K noisy action tokens `x_τ` (+ flow time τ), attending
bidirectionally among themselves and cross-attending to the whole prefix, E(ŝ) included (so the
subtask conditions the low-level actions); it predicts the velocity
`v ≈ ε − a`. The prefix does not depend on `x_τ`, so inference encodes it once and integrates the
flow with the expert alone.
"""

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from trainer.config import FLOW_STEPS, ModelConfig

__all__ = ["CameraTokenPolicy", "ModelConfig", "Prefix", "block_causal_mask"]

IMAGE_MEAN, IMAGE_STD = 0.5, 0.25  # fixed input scaling; the encoder is trained from scratch


@dataclass
class Prefix:
    tokens: torch.Tensor  # [B, S, D] final prefix hidden states
    valid: torch.Tensor  # [B, S] keys the expert may attend to
    camera: torch.Tensor | None = None  # [B, H, 9] camera-head predictions
    subtask_logits: torch.Tensor | None = None  # [B, V]
    camera_hidden: torch.Tensor | None = None  # [B, H, D] camera-token hidden states


def block_causal_mask(block: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """`[B, S, S]` boolean, True = query i may attend key j: j is valid and j's block ≤ i's block.
    Every token also attends to itself, so a padded token's row is never empty (no NaN)."""
    allowed = (block[:, None] >= block[None, :])[None] & valid[:, None, :]
    return allowed | torch.eye(block.numel(), dtype=torch.bool, device=block.device)[None]


class Attention(nn.Module):
    def __init__(self, dim: int, heads: int):
        super().__init__()
        self.heads = heads
        self.q = nn.Linear(dim, dim)
        self.kv = nn.Linear(dim, 2 * dim)
        self.out = nn.Linear(dim, dim)

    def forward(self, x: torch.Tensor, context: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
        b, n, d = x.shape
        q = self.q(x).view(b, n, self.heads, -1).transpose(1, 2)
        k, v = self.kv(context).view(b, context.shape[1], 2, self.heads, -1).permute(2, 0, 3, 1, 4)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=None if mask is None else mask[:, None])
        return self.out(y.transpose(1, 2).reshape(b, n, d))


class Block(nn.Module):
    """Pre-norm transformer block; with `cross`, a cross-attention to a memory after self-attention."""

    def __init__(self, dim: int, heads: int, mlp_ratio: float, cross: bool = False):
        super().__init__()
        self.norm = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads)
        self.cross_norm = nn.LayerNorm(dim) if cross else None
        self.cross = Attention(dim, heads) if cross else None
        self.mlp_norm = nn.LayerNorm(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(dim, hidden), nn.GELU(), nn.Linear(hidden, dim))

    def forward(self, x, mask=None, memory=None, memory_mask=None):
        h = self.norm(x)
        x = x + self.attn(h, h, mask)
        if self.cross is not None:
            x = x + self.cross(self.cross_norm(x), memory, memory_mask)
        return x + self.mlp(self.mlp_norm(x))


class ImageEncoder(nn.Module):
    """Shared by every view: a two-layer conv stem that cuts the image into (S/p)² patch tokens."""

    def __init__(self, dim: int, patch_size: int, patches: int):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, dim // 2, kernel_size=3, stride=2, padding=1),
            nn.GELU(),
            nn.Conv2d(dim // 2, dim, kernel_size=patch_size // 2, stride=patch_size // 2),
        )
        self.position = nn.Parameter(torch.randn(patches, dim) * 0.02)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = self.stem((images - IMAGE_MEAN) / IMAGE_STD)
        return x.flatten(2).transpose(1, 2) + self.position


def time_embedding(tau: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal embedding of flow time τ ∈ [0, 1] (scaled by 1000, as diffusion models do)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, device=tau.device, dtype=torch.float32) / half)
    angles = 1000.0 * tau.float()[:, None] * freqs[None]
    return torch.cat([angles.sin(), angles.cos()], dim=-1)


class CameraTokenPolicy(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = c = config
        d = c.dim
        init = lambda *shape: nn.Parameter(torch.randn(*shape) * 0.02)  # noqa: E731
        self.image_encoder = ImageEncoder(d, c.patch_size, c.patches)
        self.view_embedding = init(1 + c.wrist_views, d)  # front, left wrist, right wrist
        self.history_embedding = init(c.history, d)
        self.camera_first = init(d)
        self.camera_rest = init(d)
        self.absent_view = init(c.wrist_views, d)
        self.text_embedding = nn.Embedding(c.text_buckets + 1, d, padding_idx=0)
        self.state_projection = nn.Linear(2 * c.action_dim, d)  # values and mask: "masked" is not "zero"
        self.subtask_query = init(d)
        self.subtask_segment = init(d)  # tells the subtask's words from the task's (same word embedding)
        self.prefix = nn.ModuleList(Block(d, c.heads, c.mlp_ratio) for _ in range(c.depth))
        self.prefix_norm = nn.LayerNorm(d)
        self.camera_projector = nn.Linear(d, d)
        self.camera_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, d), nn.GELU(), nn.Linear(d, c.camera_dim))
        self.subtask_head = nn.Sequential(nn.LayerNorm(d), nn.Linear(d, max(1, len(c.subtask_vocab))))
        self.action_in = nn.Linear(c.action_dim, d)
        self.action_position = init(c.chunk_length, d)
        self.time_mlp = nn.Sequential(nn.Linear(d, d), nn.SiLU(), nn.Linear(d, d))
        self.expert = nn.ModuleList(Block(d, c.heads, c.mlp_ratio, cross=True) for _ in range(c.expert_depth))
        self.expert_norm = nn.LayerNorm(d)
        self.action_out = nn.Linear(d, c.action_dim)
        block, camera_slots = self._layout()
        self.register_buffer("block", block, persistent=False)
        self.register_buffer("camera_slots", camera_slots, persistent=False)

    def _layout(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Block id of every prefix token (history frame h → h, everything after → H) and where the
        camera tokens sit."""
        c = self.config
        per_frame = c.patches + 1
        history_blocks = torch.arange(c.history).repeat_interleave(per_frame)
        rest = c.wrist_views * c.patches + c.text_length + 2  # wrists, words, state, subtask query
        block = torch.cat([history_blocks, torch.full((rest,), c.history), torch.full((c.text_length,), c.history + 1)])
        camera_slots = torch.arange(c.history) * per_frame + c.patches
        return block, camera_slots

    @property
    def subtask_query_slot(self) -> int:
        return self.block.numel() - self.config.text_length - 1

    def encode(self, batch: dict[str, torch.Tensor], heads: bool = True) -> Prefix:
        """The prefix of a batch; with `heads`, the camera and subtask heads too. `batch["subtask_text"]`
        `[B, L]` holds the words of the subtask that conditions the actions (0 = padding)."""
        c = self.config
        front = batch["front"]
        b, h = front.shape[:2]
        if h != c.history:
            raise ValueError(f"batch has {h} history frames, the model was built for {c.history}")
        frames = self.image_encoder(front.flatten(0, 1)).view(b, h, c.patches, -1)
        frames = frames + self.view_embedding[0] + self.history_embedding[:, None]
        first = batch["first_frame"][..., None]
        camera = torch.where(first, self.camera_first, self.camera_rest) + self.history_embedding  # [B, H, D]
        history = torch.cat([frames, camera[:, :, None]], dim=2).flatten(1, 2)
        history_valid = batch["front_valid"].repeat_interleave(c.patches + 1, dim=1)

        present = batch["wrist_present"]  # [B, W]
        wrist = self.image_encoder(batch["wrist"].flatten(0, 1)).view(b, c.wrist_views, c.patches, -1)
        wrist = wrist + self.view_embedding[1:, None]
        absent = self.absent_view[None, :, None].expand_as(wrist)
        wrist = torch.where(present[..., None, None], wrist, absent).flatten(1, 2)
        first_patch = torch.arange(c.patches, device=present.device) == 0
        wrist_valid = (present[..., None] | first_patch).flatten(1)  # an absent view is its one learned token

        text = batch["text"]
        words = self.text_embedding(text)
        state = self.state_projection(torch.cat([batch["state"], batch["state_mask"].float()], dim=-1))[:, None]
        query = self.subtask_query.expand(b, 1, -1)
        always = torch.ones(b, 2, dtype=torch.bool, device=text.device)
        subtask_text = batch["subtask_text"]
        subtask_words = self.text_embedding(subtask_text) + self.subtask_segment

        x = torch.cat([history, wrist, words, state, query, subtask_words], dim=1)
        valid = torch.cat([history_valid, wrist_valid, text > 0, always, subtask_text > 0], dim=1)
        mask = block_causal_mask(self.block, valid)
        for layer in self.prefix:
            x = layer(x, mask)
        x = self.prefix_norm(x)
        prefix = Prefix(tokens=x, valid=valid)
        if heads:
            prefix.camera_hidden = x[:, self.camera_slots]
            prefix.camera = self.camera_head(self.camera_projector(prefix.camera_hidden))
            prefix.subtask_logits = self.subtask_head(x[:, self.subtask_query_slot])
        return prefix

    def forward(
        self, batch: dict[str, torch.Tensor], noisy_actions: torch.Tensor, tau: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Training's pass: the expert's velocity for `x_τ`, the camera head's poses and the subtask
        logits (plain tensors, so a DDP wrapper sees every output)."""
        prefix = self.encode(batch, heads=True)
        return self.velocity(prefix, noisy_actions, tau), prefix.camera, prefix.subtask_logits

    def velocity(self, prefix: Prefix, noisy_actions: torch.Tensor, tau: torch.Tensor) -> torch.Tensor:
        """v_θ(x_τ, τ, c): `[B, K, A]` noisy chunk and `[B]` flow times → `[B, K, A]` velocity."""
        d = self.config.dim
        x = self.action_in(noisy_actions) + self.action_position + self.time_mlp(time_embedding(tau, d))[:, None]
        memory_mask = prefix.valid[:, None, :].expand(-1, x.shape[1], -1)
        for layer in self.expert:
            x = layer(x, None, prefix.tokens, memory_mask)
        return self.action_out(self.expert_norm(x))

    @torch.no_grad()
    def generate(
        self,
        batch: dict[str, torch.Tensor],
        steps: int = FLOW_STEPS,
        noise: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """A normalized action chunk `[B, K, A]`: Euler integration of the flow from τ = 1 (noise) to 0,
        conditioned on `batch["subtask_text"]` (`trainer.infer` puts `predict_subtask`'s answer there for a
        human frame).
        The camera and subtask heads are not run (the camera head is training-only, as in the paper)."""
        c = self.config
        prefix = self.encode(batch, heads=False)
        b = prefix.tokens.shape[0]
        if noise is None:
            noise = torch.randn(b, c.chunk_length, c.action_dim, generator=generator)
        x = noise.to(prefix.tokens.device, prefix.tokens.dtype)
        dt = 1.0 / steps
        for k in range(steps):
            tau = torch.full((b,), 1.0 - k * dt, device=x.device)
            x = x - dt * self.velocity(prefix, x, tau)
        return x

    @torch.no_grad()
    def predict_subtask(self, batch: dict[str, torch.Tensor]) -> torch.Tensor | None:
        """`[B]` vocabulary indices of the subtask head's answer, or None when the model has no
        subtask vocabulary (its mixture had no subtasks). The subtask's words do not reach the head,
        so whatever `batch["subtask_text"]` holds does not change the answer."""
        if not self.config.subtask_vocab:
            return None
        return self.encode(batch, heads=True).subtask_logits.argmax(dim=-1)
