"""Two critics built from the same seed, for old-vs-new bit-identity tests."""

from __future__ import annotations

import torch

from lcgym_algos.critics import Critic, make_critic


def critic_pair(config, general) -> list[tuple[Critic, torch.Generator]]:
    """Two (critic, generator) pairs built identically from seed 3 for BoxClose."""
    out = []
    for _ in range(2):
        generator = torch.Generator().manual_seed(3)
        out.append((make_critic(config, "boxclose", general.labels, generator), generator))
    return out
