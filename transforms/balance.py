"""Mixture weights and a balanced sampler: human : robot = 1 : 1, sources within a group by weight.

`mixture_weights` is what export writes into mixture.json; `BalancedSampler` is what a trainer draws
from. Both take the same shard descriptions: dicts with `name`, `group` ("human"/"robot") and
`frames`, optionally `source_weight` to override the default (proportional to frames), and
optionally `clip_frames` (the shard's clips' lengths, in frame order) with `clip_priority` (one
non-negative weight per clip): frames within that shard are then drawn in proportion to their
clip's priority instead of uniformly.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray


def mixture_weights(
    shards: Sequence[Mapping[str, Any]], group_weights: dict[str, float] | None = None
) -> NDArray[np.float64]:
    """Probability of drawing a sample from each shard.

    Groups present share the mass by `group_weights` (default equal: 1:1 human:robot); within a group
    each shard's share is its `source_weight` (default its frame count) over the group's total.
    """
    groups = sorted({s["group"] for s in shards})
    gw = dict.fromkeys(groups, 1.0) if group_weights is None else {g: float(group_weights.get(g, 0.0)) for g in groups}
    total = sum(gw.values())
    if total <= 0:
        raise ValueError(f"group weights {group_weights} give no mass to the groups present {groups}")
    raw = np.array([float(s.get("source_weight", s["frames"])) for s in shards])
    out = np.zeros(len(shards))
    for g in groups:
        members = np.array([s["group"] == g for s in shards])
        within = raw[members].sum()
        if within > 0:
            out[members] = gw[g] / total * raw[members] / within
    return out


@dataclass
class BalancedSampler:
    """Draws (shard, frame) pairs with the mixture weights; the same seed gives the same draws."""

    shards: Sequence[Mapping[str, Any]]  # the shard descriptions of the module docstring
    seed: int = 0
    group_weights: dict[str, float] | None = None

    def __post_init__(self) -> None:
        self.weights = mixture_weights(self.shards, self.group_weights)
        self._rng = np.random.default_rng(self.seed)
        self._clips = [_clip_table(s) for s in self.shards]

    def draw(self, count: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """`count` shard indices and, per draw, a frame index within that shard: uniform, or (a shard
        with `clip_priority`) by the priority of its clip. One uniform number per draw either way, so
        equal priorities draw what uniform frames draw (up to rounding at clip edges)."""
        shard = self._rng.choice(len(self.shards), size=count, p=self.weights)
        frames = np.array([s["frames"] for s in self.shards], dtype=np.int64)
        u = self._rng.random(count)
        frame = (u * frames[shard]).astype(np.int64)
        for i in np.unique(shard):
            if self._clips[i] is not None:
                picked = shard == i
                frame[picked] = _weighted_frames(u[picked], *self._clips[i])
        return shard, frame


ClipTable = tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]


def _clip_table(shard: Mapping[str, Any]) -> ClipTable | None:
    """(cumulative probability before each clip, each clip's probability, first frame, length) of the
    clips of non-zero priority, or None for a shard drawn uniformly."""
    if "clip_priority" not in shard:
        return None
    lengths = np.asarray(shard["clip_frames"], dtype=np.int64)
    mass = np.asarray(shard["clip_priority"], dtype=np.float64) * lengths
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    drawn = mass > 0  # a clip of priority 0 is never drawn
    p = mass[drawn] / mass[drawn].sum()
    return np.concatenate([[0.0], np.cumsum(p)[:-1]]), p, starts[drawn], lengths[drawn]


def _weighted_frames(
    u: NDArray[np.float64],
    before: NDArray[np.float64],
    p: NDArray[np.float64],
    starts: NDArray[np.int64],
    lengths: NDArray[np.int64],
) -> NDArray[np.int64]:
    """Inverse CDF over the clips, then the rest of `u` within the clip picks its frame uniformly."""
    clip = np.clip(np.searchsorted(before, u, side="right") - 1, 0, len(p) - 1)
    within = np.clip((u - before[clip]) / p[clip], 0.0, 1.0)
    frame: NDArray[np.int64] = starts[clip] + np.minimum((within * lengths[clip]).astype(np.int64), lengths[clip] - 1)
    return frame
