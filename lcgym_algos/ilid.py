"""ILID: imitation from the expert and the D_G steps whose resultant states look expert-like
(Yue et al. 2024), re-implemented from the paper's description (its code has no licence).

1. A state-only discriminator d(s) = σ(f(s)) learns D_E states (positive) against D_G states
   (unlabelled, D_G ⊇ D_E) with the non-negative positive-unlabelled loss of class prior η
   (by default the share of D_E's steps in D_G; a prior of 0.5 on 5%-scale BoxClose, where
   that share is 4%, scored 67% of D_G as expert-like and left the policy at 0% success):
   η E_E[−log d] + max(0, E_G[−log(1 − d)] − η E_E[−log(1 − d)]).
2. Selection: a D_G step (s_t, a_t, s_{t+1}) whose resultant state scores d(s_{t+1}) ≥
   ``threshold`` gets weight 1; the ``rollback`` steps before it in its episode get
   ``decay``^j (j = 1 … rollback; a step keeps its largest weight).
3. BC on both: L = E_E ‖a − π(s)‖² + E_sel[w ‖a − π(s)‖²], the selected steps drawn
   uniformly with replacement.

The policy is the BC policy (a deterministic MLP, the paper's BC learning rates). The
discriminator trains in a run stage before the policy's (:class:`DiscriminatorFit`,
``disc_steps`` updates from the learner's critic stream, so the policy's initialisation and
batch order match BC's); it checkpoints and resumes like every stage, and a learner whose
discriminator is trained (a loaded one) skips it.
Shapes: obs (B, O) normalised, actions (B, A) in [−1, 1].

Logged (``selection``, also in every log row): the selected share of D_G, the share of the
selection that are expert steps against D_G's expert share, the discriminator's accuracy at
0.5 on D_G's expert vs other states, and the 90% quantile and maximum of d(s_{t+1}) on D_G.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from lcgym_algos.base import Learner
from lcgym_algos.config import LearnerConfig
from lcgym_algos.data import TransitionData
from lcgym_algos.fields import fraction, positive
from lcgym_algos.init import init_weights
from lcgym_algos.loop import stage_logger
from lcgym_algos.nets import mlp
from lcgym_algos.run import Sink, Stage
from lcgym_algos.sampling import BatchSampler, Samplers

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches
    from lcgym_algos.train_log import TrainLogger


@dataclasses.dataclass
class ILIDConfig(LearnerConfig):
    """ILID (paper's tables: policy as BC; discriminator MLP [256], lr 1e-4; threshold 0.89,
    rollback 3-5 steps, decay 0.9).

    Attributes:
        hidden: hidden sizes of the policy.
        activation: hidden activation of the policy.
        disc_hidden: hidden sizes of the state discriminator.
        disc_lr: discriminator learning rate.
        disc_steps: discriminator updates before the policy trains.
        disc_batch_size: discriminator batch (from D_E and from D_G each).
        eta: η, the positive class prior of the PU loss: the share of expert-like states in
            D_G; 0 takes the share of D_E's steps in D_G (D_G ⊇ D_E).
        threshold: selection threshold on d(s_{t+1}).
        rollback: steps before a selected step that are selected too.
        decay: weight decay per rollback step.
    """

    hidden: tuple[int, ...] = (256, 256)
    activation: str = "relu"
    disc_hidden: tuple[int, ...] = (256,)
    disc_lr: float = positive(1e-4)
    disc_steps: int = 5000
    disc_batch_size: int = positive(256)
    eta: float = fraction(0.0)
    threshold: float = fraction(0.89, closed=True)
    rollback: int = 3
    decay: float = fraction(0.9, closed=True)


def rollback_weights(
    selected: torch.Tensor, episode: torch.Tensor, rollback: int, decay: float
) -> torch.Tensor:
    """Weights (N,) of D_G steps: 1 where ``selected``, decay^j for the j-th step before a
    selected one in the same episode (j ≤ ``rollback``), the largest where several apply."""
    weight = selected.float()
    for j in range(1, rollback + 1):
        later = torch.zeros_like(weight)
        same = episode[:-j] == episode[j:]
        later[:-j] = torch.where(same, selected[j:].float() * decay**j, torch.zeros(()))
        weight = torch.maximum(weight, later)
    return weight


class ILIDLearner(Learner):
    """State discriminator (trained first), then BC on D_E and the selected D_G steps."""

    config: ILIDConfig
    data_needs = ("expert",)

    def build(self, obs_dim: int, act_dim: int) -> None:
        config = self.config
        self.policy = init_weights(
            mlp(obs_dim, config.hidden, act_dim, config.activation), self.generator
        )
        self.discriminator = init_weights(
            mlp(obs_dim, config.disc_hidden, 1), self.critic_generator
        )
        self.discriminator.register_buffer("trained", torch.zeros((), dtype=torch.bool))
        self.optimizer = torch.optim.Adam(self.policy.parameters(), lr=config.lr)
        self.disc_optimizer = torch.optim.Adam(self.discriminator.parameters(), lr=config.disc_lr)

    def modules(self) -> dict[str, nn.Module]:
        return {"policy": self.policy, "discriminator": self.discriminator}

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"policy": self.optimizer}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy(obs)

    def score(self, obs: torch.Tensor) -> torch.Tensor:
        """d(s) (B,) of normalised states."""
        return torch.sigmoid(self.discriminator(obs).squeeze(-1))

    def stages_before_policy(
        self, expert: TransitionData, general: TransitionData, logger: TrainLogger | None
    ) -> list[Stage]:
        """The discriminator's stage (none once it is trained, or with ``disc_steps`` 0)."""
        if bool(self.discriminator.trained) or self.config.disc_steps <= 0:
            return []
        fit = DiscriminatorFit(self, expert, general)
        return [fit.stage(stage_logger(logger, "discriminator"))]

    def use_data(self, expert: TransitionData, general: TransitionData) -> None:
        """Select D_G steps by the trained discriminator (step 2)."""
        assert self.normalizer is not None
        with torch.no_grad():
            next_scores = self.score(self.normalizer.obs(general.next_obs.to(self.device)))
            scores = self.score(self.normalizer.obs(general.obs.to(self.device)))
        selected = next_scores.cpu() >= self.config.threshold
        weight = rollback_weights(
            selected, general.episode, self.config.rollback, self.config.decay
        )
        keep = weight > 0
        self.selected = general.subset(keep)
        self.selected_weight = weight[keep].to(self.device)
        is_expert = general.is_expert.bool()
        chosen = keep & is_expert
        self.selection = {
            "selected_share": float(keep.float().mean()),
            "selected_expert_share": float(chosen.sum() / max(1, int(keep.sum()))),
            "general_expert_share": float(is_expert.float().mean()),
            "d_accuracy": float(((scores.cpu() >= 0.5) == is_expert).float().mean()),
            # how far the threshold is from D_G's resultant-state scores
            "next_score_q90": float(next_scores.quantile(0.9)),
            "next_score_max": float(next_scores.max()),
        }

    def train_step(self, batches: Batches) -> dict[str, float]:
        expert = batches.expert()
        bc_e = ((self.policy(expert["obs"]) - expert["action"]) ** 2).sum(-1).mean()
        loss, stats = bc_e, {}
        if len(self.selected):
            # with replacement from the learner's generator: a resumed run draws the same rows
            rows = torch.randint(
                len(self.selected), (self.config.batch_size,), generator=self.generator
            )
            batch = self.batch_tensors(self.selected, rows, "general")
            per_step = ((self.policy(batch["obs"]) - batch["action"]) ** 2).sum(-1)
            bc_sel = (self.selected_weight[rows.to(self.device)] * per_step).mean()
            loss = loss + bc_sel
            stats["bc_selected"] = float(bc_sel.detach())
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        return {
            "loss": float(loss.detach()),
            "bc_expert": float(bc_e.detach()),
            **stats,
            **self.selection,
        }


class DiscriminatorFit:
    """ILID's discriminator training (step 1) as a run :class:`~lcgym_algos.run.Trainable`:
    D_E and D_G batches of ``disc_batch_size`` from two samplers on the critic generator."""

    label = "discriminator"

    def __init__(
        self, learner: ILIDLearner, expert: TransitionData, general: TransitionData
    ) -> None:
        self.learner, self.expert, self.general = learner, expert, general
        config, generator = learner.config, learner.critic_generator
        self.eta = config.eta or float(general.is_expert.float().mean())
        self.samplers = Samplers(
            positive=BatchSampler(len(expert), config.disc_batch_size, generator),
            unlabelled=BatchSampler(len(general), config.disc_batch_size, generator),
        )
        self.positives: torch.Tensor | None = None
        self.unlabelled: torch.Tensor | None = None

    def stage(self, logger: TrainLogger | None) -> Stage:
        """The run stage of ``disc_steps`` updates (constant learning rate, no evaluation)."""
        learner = self.learner
        config, every = learner.config, learner.run.log_every
        return Stage(
            name="discriminator",
            trainable=self,
            update=self.update,
            updates=config.disc_steps,
            optimizers=lambda: [learner.disc_optimizer],
            generator=learner.critic_generator,
            stream=self.samplers,
            sink=Sink(every, logger, window=every, key="discriminator_loss"),
            checkpoint_every=learner.run.checkpoint_every,
            opening=(
                f"{learner.name} discriminator: {config.disc_steps} updates "
                f"(batch {config.disc_batch_size} of D_E and of D_G)"
            ),
            eta=lambda ms, left: (
                f"{learner.name} discriminator: {ms:.0f} ms/update, about {left} left"
            ),
        )

    def update(self) -> dict[str, float]:
        """One step of the non-negative PU loss (module docstring, step 1)."""
        assert self.positives is not None and self.unlabelled is not None
        discriminator, optimizer = self.learner.discriminator, self.learner.disc_optimizer
        logit_p = discriminator(self.positives[self.samplers["positive"].next()]).squeeze(-1)
        logit_u = discriminator(self.unlabelled[self.samplers["unlabelled"].next()]).squeeze(-1)
        softplus = nn.functional.softplus  # −log σ(x) = softplus(−x), −log(1 − σ(x)) = softplus(x)
        negative_risk = softplus(logit_u).mean() - self.eta * softplus(logit_p).mean()
        loss = self.eta * softplus(-logit_p).mean() + negative_risk.clamp_min(0.0)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return {"loss": float(loss.detach())}

    def prepare(self) -> None:
        learner = self.learner
        assert learner.normalizer is not None
        self.positives = learner.normalizer.obs(self.expert.obs.to(learner.device))
        self.unlabelled = learner.normalizer.obs(self.general.obs.to(learner.device))
        learner.discriminator.train()

    def state(self) -> dict[str, Any]:
        return {"weights": self.learner.discriminator.state_dict()}

    def load_state(self, state: dict[str, Any]) -> None:
        self.learner.discriminator.load_state_dict(state["weights"])

    def finish(self) -> None:
        self.learner.discriminator.trained.fill_(True)
        self.learner.discriminator.eval()
