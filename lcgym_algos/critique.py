"""The language-critique loss and its cached expert term.

L_LC(π_θ, π_E) = [ L_critic(π_θ) − sg(L_critic(π_E)) ]_+       (Eq. L_LC; batch expectations)

For LC-DP both expectations carry the weight ω^k = ᾱ_k / (1 − ᾱ_k) of each sample's diffusion
step (Eqs. L̃_CE, L̃_LC). The critic is frozen, so L_critic at the expert action is a constant per
sample: :class:`CritiqueTerm` computes it once for all of D_E and reuses it
(``recompute=True`` evaluates it every batch instead; both give the same loss).
"""

from __future__ import annotations

import torch

from lcgym_algos.critics.base import Critic, take
from lcgym_algos.data import Normalizer, TransitionData, normalized_batch


def critique_loss(
    policy_loss: torch.Tensor, expert_loss: torch.Tensor, weight: torch.Tensor | None = None
) -> torch.Tensor:
    """[E[w·ℓ(π_θ)] − sg(E[w·ℓ(π_E)])]_+ over a batch; ``weight`` defaults to 1."""
    if weight is None:
        weight = torch.ones_like(policy_loss)
    gap = (weight * policy_loss).mean() - (weight * expert_loss).detach().mean()
    return torch.clamp(gap, min=0.0)


class CritiqueTerm:
    """A frozen critic bound to D_E: per-sample ℓ at policy actions and (cached) at a^E."""

    def __init__(
        self,
        critic: Critic,
        expert: TransitionData,
        normalizer: Normalizer,
        recompute: bool = False,
        chunk: int = 256,
    ) -> None:
        self.critic = critic
        self.recompute = recompute
        self.device = next(critic.parameters()).device
        self.targets = critic.targets(expert)
        self.normalizer = normalizer
        self.expert = expert
        self.cached: torch.Tensor | None = None
        if not recompute:
            self.cached = self._expert_loss_all(chunk)

    @torch.no_grad()
    def _expert_loss_all(self, chunk: int) -> torch.Tensor:
        losses = []
        for start in range(0, len(self.expert), chunk):
            index = torch.arange(start, min(start + chunk, len(self.expert)))
            obs, action = self._expert_batch(index)
            losses.append(self.critic.loss(obs, action, take(self.targets, index, self.device)))
        return torch.cat(losses)

    def _expert_batch(self, index: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        batch = normalized_batch(self.expert, self.normalizer, self.device, index)
        return batch["obs"], batch["action"]

    def expert_loss(self, index: torch.Tensor) -> torch.Tensor:
        """ℓ(s, a^E) of D_E rows ``index`` (B,), constant w.r.t. every trainable parameter."""
        if self.cached is not None:
            return self.cached[index.to(self.cached.device)]
        obs, action = self._expert_batch(index)
        with torch.no_grad():
            return self.critic.loss(obs, action, take(self.targets, index, self.device))

    def policy_loss(
        self, index: torch.Tensor, obs: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """ℓ(s, â) of D_E rows ``index`` at normalized actions (B,); grads reach ``action``."""
        return self.critic.loss(obs, action, take(self.targets, index, self.device))
