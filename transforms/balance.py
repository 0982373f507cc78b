"""Mixture weights and a balanced sampler: human : robot = 1 : 1, sources within a group by weight.

`mixture_weights` is what export writes into mixture.json; `BalancedSampler` is what a trainer draws
from. Both take the same shard descriptions: dicts with `name`, `group` ("human"/"robot") and
`frames`, optionally `source_weight` to override the default (proportional to frames).
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


def mixture_weights(shards: list[dict], group_weights: dict[str, float] | None = None) -> NDArray[np.float64]:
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

    shards: list[dict]
    seed: int = 0
    group_weights: dict[str, float] | None = None

    def __post_init__(self) -> None:
        self.weights = mixture_weights(self.shards, self.group_weights)
        self._rng = np.random.default_rng(self.seed)

    def draw(self, count: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """`count` shard indices and, per draw, a frame index uniform within that shard."""
        shard = self._rng.choice(len(self.shards), size=count, p=self.weights)
        frames = np.array([s["frames"] for s in self.shards], dtype=np.int64)
        frame = (self._rng.random(count) * frames[shard]).astype(np.int64)
        return shard, frame
