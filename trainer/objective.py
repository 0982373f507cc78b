"""The recipe's losses (paper: Training Recipe), each evaluated only where its supervision exists.

    L_cam  = L1(trans) + L1(rot) + λ_fov·L1(fov)                        on valid camera targets, λ_fov = 0.5
    L_flow = ‖v_θ(x_τ, τ, c) − (ε − a)‖², x_τ = τ·ε + (1 − τ)·a          on unmasked action entries
    mid:  L = L_subtask^H + λ_H·L_flow^H + L_flow^R + λ_C·L_cam          λ_H = λ_C = 0.2
    post: L = L_flow + λ_C·L_cam

Every term is a masked mean: Σ(mask·error) / max(Σ mask, 1), so a term whose supervision is absent from
the batch is exactly zero and contributes no gradient. The FAST token losses are out of scope (see the
package docstring).
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F

from trainer.model import CameraTokenPolicy

LAMBDA_H = 0.2  # human flow weight in co-training
LAMBDA_C = 0.2  # camera loss weight
LAMBDA_FOV = 0.5  # fov weight inside L_cam
TAU_MIN = 1e-3


@dataclass(frozen=True)
class Preset:
    name: str
    description: str
    sources: tuple[str, ...] | None  # shards of these sources (None: every shard of the mixture)
    groups: tuple[str, ...]  # groups that must be present
    weights: dict[str, float]  # loss term → its weight in L

    @property
    def terms(self) -> tuple[str, ...]:
        return tuple(self.weights)


PRESETS = {
    "mid": Preset(
        "mid",
        "human-robot co-training, human:robot 1:1",
        sources=None,
        groups=("human", "robot"),
        weights={"subtask_h": 1.0, "flow_h": LAMBDA_H, "flow_r": 1.0, "cam": LAMBDA_C},
    ),
    "post": Preset(
        "post",
        "post-training on AMP teleoperation data only",
        sources=("amp",),
        groups=("robot",),
        weights={"flow": 1.0, "cam": LAMBDA_C},
    ),
}


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp(min=1.0)


def camera_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Component-wise L1 on translation, quaternion and fov of the valid camera tokens `[B, H]`."""
    err = (pred - target).abs()
    v = valid[..., None]
    trans = masked_mean(err[..., 0:3], v.expand(*valid.shape, 3))
    rot = masked_mean(err[..., 3:7], v.expand(*valid.shape, 4))
    fov = masked_mean(err[..., 7:9], v.expand(*valid.shape, 2))
    return trans + rot + LAMBDA_FOV * fov


def subtask_loss(logits: torch.Tensor, target: torch.Tensor, supervised: torch.Tensor) -> torch.Tensor:
    """Cross-entropy over the subtask vocabulary on the samples that carry a subtask."""
    safe = torch.where(supervised, target, torch.zeros_like(target))  # any class: weighted by 0 below
    ce = F.cross_entropy(logits, safe.clamp(max=logits.shape[-1] - 1), reduction="none")
    return masked_mean(ce, supervised)


def sample_flow(actions: torch.Tensor, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
    """Noise ε ~ N(0, I) and flow time τ ~ Beta(1.5, 1) on [τ_min, 1] (more weight near the noise end,
    as π0 samples it), drawn on the CPU so a seed gives the same draws on any device."""
    b = actions.shape[0]
    noise = torch.randn(actions.shape, generator=generator)
    u = torch.rand(b, generator=generator)
    tau = u.pow(1.0 / 1.5) * (1.0 - TAU_MIN) + TAU_MIN  # inverse CDF of Beta(1.5, 1) is u^(1/1.5)
    return noise.to(actions.device, actions.dtype), tau.to(actions.device, actions.dtype)


def loss_terms(
    model: CameraTokenPolicy,
    batch: dict[str, torch.Tensor],
    preset: Preset,
    generator: torch.Generator | None = None,
    noise: torch.Tensor | None = None,
    tau: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The preset's loss terms and their weighted sum `total`, all scalars."""
    actions = batch["action"]
    if noise is None or tau is None:
        noise, tau = sample_flow(actions, generator)
    t = tau[:, None, None]
    noisy = t * noise + (1.0 - t) * actions
    velocity, camera, subtask_logits = model(batch, noisy, tau)  # through forward: DDP syncs the gradients
    squared = (velocity.float() - (noise - actions)).pow(2)
    mask = batch["action_mask"]
    human = batch["human"][:, None, None]
    terms: dict[str, torch.Tensor] = {}
    for name in preset.terms:
        if name == "flow":
            terms[name] = masked_mean(squared, mask)
        elif name == "flow_h":
            terms[name] = masked_mean(squared, mask & human)
        elif name == "flow_r":
            terms[name] = masked_mean(squared, mask & ~human)
        elif name == "cam":
            terms[name] = camera_loss(camera.float(), batch["camera_target"], batch["camera_valid"])
        elif name == "subtask_h":
            target = batch["subtask"]
            terms[name] = subtask_loss(subtask_logits.float(), target, batch["human"] & (target >= 0))
        else:
            raise ValueError(f"unknown loss term {name!r}")
    terms["total"] = sum(preset.weights[k] * terms[k] for k in preset.terms)
    return terms
