"""The language-critique loss and its cached expert term.

L_LC(π_θ, π_E) = [ L_critic(π_θ) − sg(L_critic(π_E)) ]_+       (Eq. L_LC; batch expectations)

The expectations are over the paper's micro-batch: it trains LC-BC / LC-DP with batches of 16
and gradient accumulation, so the hinge is applied per 16 samples and the accumulated gradient
is that of the mean of the micro-batch hinges. Inside a larger batch the same loss is the mean
over groups g of ``group`` samples (:func:`critique_loss`)::

    L_LC = 1/G Σ_g [ mean_{i∈g} w_i ℓ(s_i, π_θ(s_i)) − sg(mean_{i∈g} w_i ℓ(s_i, a^E_i)) ]_+

(one hinge over a whole batch of 128 is a different loss: a gap of one group can be cancelled
by another's surplus). Evaluating only the first m of the G groups (the batch is a random
draw, so they are a random subset) is an unbiased estimate of this loss and of its gradient,
with more variance, at m/G of the critic's cost (``LearnerConfig.lc_microbatches``).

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
    policy_loss: torch.Tensor,
    expert_loss: torch.Tensor,
    weight: torch.Tensor | None = None,
    group: int = 0,
) -> torch.Tensor:
    """Mean over groups of ``group`` samples of [E_g[w·ℓ(π_θ)] − sg(E_g[w·ℓ(π_E)])]_+ (Eq. L_LC).

    ``policy_loss``, ``expert_loss`` and ``weight`` (default 1) are per sample, shape (B,);
    consecutive runs of ``group`` samples are one micro-batch (the last may be shorter);
    ``group`` 0 (or ≥ B) is one hinge over the whole batch. Returns a scalar.
    """
    return torch.clamp(critique_gaps(policy_loss, expert_loss, weight, group), min=0.0).mean()


def critique_gaps(
    policy_loss: torch.Tensor,
    expert_loss: torch.Tensor,
    weight: torch.Tensor | None = None,
    group: int = 0,
) -> torch.Tensor:
    """Per-group gaps (G,) E_g[w·ℓ(π_θ)] − sg(E_g[w·ℓ(π_E)]) before the hinge; the share of
    positive gaps is the hinge's activity (only those groups send a gradient)."""
    if weight is None:
        weight = torch.ones_like(policy_loss)
    policy = weight * policy_loss
    expert = (weight * expert_loss).detach()
    size = group if 0 < group < len(policy) else len(policy)
    pairs = zip(policy.split(size), expert.split(size), strict=True)
    return torch.stack([p.mean() - e.mean() for p, e in pairs])


def critique_rows(batch: int, group: int, microbatches: int) -> int:
    """Rows of a batch of ``batch`` the critique sees: the first ``microbatches`` groups of
    ``group`` (all rows when either is 0)."""
    if group <= 0 or microbatches <= 0:
        return batch
    return min(batch, group * microbatches)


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
        self.active = torch.zeros(())
        """Share of the last :meth:`loss`'s groups with an active hinge (a positive gap)."""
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
        if self.cached is not None and not self.recompute:
            return self.cached[index.to(self.cached.device)]
        obs, action = self._expert_batch(index)
        with torch.no_grad():
            return self.critic.loss(obs, action, take(self.targets, index, self.device))

    def policy_loss(
        self, index: torch.Tensor, obs: torch.Tensor, action: torch.Tensor
    ) -> torch.Tensor:
        """ℓ(s, â) of D_E rows ``index`` at normalized actions (B,); grads reach ``action``."""
        return self.critic.loss(obs, action, take(self.targets, index, self.device))

    def loss(
        self,
        index: torch.Tensor,
        obs: torch.Tensor,
        action: torch.Tensor,
        weight: torch.Tensor | None = None,
        group: int = 0,
        microbatches: int = 0,
    ) -> torch.Tensor:
        """L_LC (Eq. L_LC; Eq. L̃_LC with ``weight`` = ω^k) of a batch: per-group hinges.

        ``index`` (B,) D_E rows, ``obs`` (B, O) and ``action`` (B, A) normalized (gradients
        reach ``action``), ``weight`` (B,). Only the first ``microbatches`` groups of ``group``
        rows are scored (0: all); the critic runs on those rows only. Returns a scalar.
        """
        rows = critique_rows(len(index), group, microbatches)
        if rows < len(index):
            index, obs, action = index[:rows], obs[:rows], action[:rows]
            weight = None if weight is None else weight[:rows]
        gaps = critique_gaps(
            self.policy_loss(index, obs, action), self.expert_loss(index), weight, group
        )
        self.active = (gaps.detach() > 0).float().mean()
        return torch.clamp(gaps, min=0.0).mean()
