"""lcgym datasets as ``d3rlpy.dataset.MDPDataset`` (optional extra ``lcgym[d3rlpy]``).

``to_mdp_dataset`` builds the dataset from :func:`lcgym.data.to_arrays` (aligned s_t, a_t,
r_t): rewards are the label rewards (``critique_reward``, the conversion of Cao et al. the
paper follows) or the env's, ``terminals`` the env's terminations and ``timeouts`` its
truncations that are not terminations. d3rlpy splits episodes at ``terminals | timeouts``; an
lcgym episode that ends with neither (a recipe's step budget cut it) gets a timeout on its last
step, so d3rlpy never joins two episodes. d3rlpy drops the last step of a timed-out episode
(it has no stored next observation), so its ``transition_count`` is N minus the number of
timed-out episodes.

Use ``d3rlpy.datasets.get_minari`` on lcgym datasets at your peril: it stacks each episode's
T + 1 observations against its T actions, so its rows drift by one step per episode.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from lcgym.utils import require
from lcgym_algos.base import Learner
from lcgym_algos.config import LearnerConfig
from lcgym_algos.fields import FREE, RULE, positive

if TYPE_CHECKING:
    from lcgym_algos.loop import Batches

REWARDS = ("label", "env")
"""``label``: the label reward of each transition; ``env``: the env's reward."""


__all__ = [
    "D3rlpyConfig",
    "D3rlpyLearner",
    "d3rlpy_learner",
    "import_d3rlpy",
    "make_d3rlpy_config",
    "mdp_arrays",
    "to_mdp_dataset",
]


def import_d3rlpy() -> Any:
    """``import d3rlpy`` (MissingDependencyError naming the extra if absent), without the
    notice its top-level ``import gym`` prints to stderr (lcgym uses gymnasium only)."""
    require("d3rlpy", "lcgym[d3rlpy]")
    with contextlib.redirect_stderr(io.StringIO()):
        import d3rlpy
    return d3rlpy


def episode_ends(episode: np.ndarray) -> np.ndarray:
    """Bool (N,): the last row of each episode in ``episode`` ids (N,)."""
    ends = np.zeros(len(episode), dtype=bool)
    ends[:-1] = episode[1:] != episode[:-1]
    ends[-1] = True
    return ends


def mdp_arrays(arrays: dict[str, Any], reward: str = "label") -> dict[str, np.ndarray]:
    """The five arrays of an ``MDPDataset`` from :func:`lcgym.data.to_arrays` output."""
    if reward not in REWARDS:
        raise ValueError(f"reward must be one of {', '.join(REWARDS)}, got {reward!r}")
    terminals = np.asarray(arrays["terminals"], dtype=bool)
    timeouts = np.asarray(arrays["timeouts"], dtype=bool)
    cut = episode_ends(np.asarray(arrays["episode"])) & ~terminals & ~timeouts
    rewards = arrays["rewards"] if reward == "label" else arrays["env_rewards"]
    return {
        "observations": np.asarray(arrays["observations"], dtype=np.float32),
        "actions": np.asarray(arrays["actions"], dtype=np.float32),
        "rewards": np.asarray(rewards, dtype=np.float32),
        "terminals": terminals.astype(np.float32),
        "timeouts": (timeouts | cut).astype(np.float32),
    }


def to_mdp_dataset(dataset: Any, reward: str = "label") -> Any:
    """A ``d3rlpy.dataset.MDPDataset`` of an lcgym dataset (id, Minari dataset or episodes)."""
    import_d3rlpy()
    from d3rlpy.dataset import MDPDataset

    from lcgym.data import to_arrays

    return MDPDataset(**mdp_arrays(to_arrays(dataset), reward))


# --------------------------------------------------------------------------- learners
@dataclasses.dataclass
class D3rlpyConfig(LearnerConfig):
    """Any continuous-action Q-learning algorithm of d3rlpy, inside lcgym's learner contract.

    Attributes:
        algo: the d3rlpy config class (``"IQLConfig"``, ``"CQLConfig"``, ...), its defaults.
        options: d3rlpy config fields set on top (``options.expectile=0.8`` on the command
            line, ``options={"expectile": 0.8}`` in Python).

    ``lr`` is not passed on: the d3rlpy config's own learning rates apply (set them in
    ``options``); the loop's schedule scales them. The run setting ``epochs`` counts passes
    over D_G (the dataset stream) when ``steps`` is 0.
    """

    algo: str = "IQLConfig"
    options: dict[str, Any] = dataclasses.field(default_factory=dict, metadata={RULE: FREE})
    batch_size: int = positive(256)


class D3rlpyLearner(Learner):
    """Wraps a d3rlpy algorithm: its networks and optimizers are this learner's modules and
    optimizers (saved, checkpointed, scheduled by the loop), its update runs on lcgym's
    normalised D_G batches (obs z-scored, actions in [−1, 1], label rewards, terminals).

    d3rlpy draws its noise from torch's global generator; each update runs inside a fork of
    it whose state this learner owns (seeded from ``config.seed``, saved in checkpoints), so
    runs are deterministic and resume bit-identically.
    """

    config: D3rlpyConfig
    data_needs = ("dataset",)
    epoch_data = "dataset"

    def d3rlpy_config(self) -> Any:
        """The d3rlpy config this learner trains (subclasses map their fields onto it)."""
        return make_d3rlpy_config(self.config.algo, self.config.batch_size, self.config.options)

    def build(self, obs_dim: int, act_dim: int) -> None:
        import_d3rlpy()
        from d3rlpy.constants import ActionSpace

        cuda = f"cuda:{self.device.index or 0}"
        self.d3rlpy_device = "cpu:0" if self.device.type == "cpu" else cuda
        self.algo = self.d3rlpy_config().create(device=self.d3rlpy_device)
        if self.algo.get_action_type() != ActionSpace.CONTINUOUS:
            raise ValueError(f"{self.config.algo}: lcgym tasks have continuous actions")
        seed = int(torch.randint(2**62, (1,), generator=self.generator))
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.algo.create_impl((obs_dim,), act_dim)
            self.rng_state = torch.get_rng_state()
        self.impl = self.algo.impl
        self.latest: dict[str, float] = {}

    def modules(self) -> dict[str, nn.Module]:
        return dict(self.impl.modules.get_torch_modules())

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        from d3rlpy.optimizers import OptimizerWrapper

        modules = self.impl.modules
        wrappers = {f.name: getattr(modules, f.name) for f in dataclasses.fields(modules)}
        return {k: w.optim for k, w in wrappers.items() if isinstance(w, OptimizerWrapper)}

    def d3rlpy_batch(self, batch: dict[str, torch.Tensor]) -> Any:
        """A ``TorchMiniBatch`` of an lcgym dataset batch: rewards, terminals (B, 1)."""
        from d3rlpy.torch_utility import TorchMiniBatch

        rewards = batch["label_reward"].float()[:, None]
        return TorchMiniBatch(
            observations=batch["obs"],
            actions=batch["action"],
            rewards=rewards,
            next_observations=batch["next_obs"],
            next_actions=torch.zeros_like(batch["action"]),  # no SARSA algorithms here
            returns_to_go=torch.zeros_like(rewards),
            terminals=batch["terminals"].float()[:, None],
            intervals=torch.ones_like(rewards),
            device=self.d3rlpy_device,
        )

    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, float]:
        """One d3rlpy update on an lcgym batch, on this learner's own global-RNG stream."""
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(self.rng_state)
            losses = self.impl.update(self.d3rlpy_batch(batch), self.step)
            self.rng_state = torch.get_rng_state()
        # d3rlpy skips some terms on some updates (TD3's delayed actor): log the latest value
        # of each, so every row has the same keys
        self.latest.update({k: float(v) for k, v in losses.items()})
        return dict(self.latest)

    def train_step(self, batches: Batches) -> dict[str, float]:
        losses = self.update(batches.dataset())
        return {"loss": losses.get("critic_loss", next(iter(losses.values()), 0.0)), **losses}

    def act(self, obs: torch.Tensor) -> torch.Tensor:
        return self.impl.predict_best_action(obs)

    def state(self) -> dict[str, Any]:
        return {**super().state(), "torch_rng": self.rng_state, "latest": dict(self.latest)}

    def load_state(self, state: dict[str, Any]) -> None:
        super().load_state(state)
        self.rng_state = state["torch_rng"]
        self.latest = dict(state["latest"])


def encoder_factory(hidden: tuple[int, ...]) -> Any:
    """d3rlpy's MLP encoder with ``hidden`` sizes (its default: (256, 256))."""
    from d3rlpy.models import VectorEncoderFactory

    return VectorEncoderFactory(hidden_units=list(hidden))


def actor_critic_fields(config: Any) -> dict[str, Any]:
    """The d3rlpy fields an actor-critic config takes from lcgym's: encoders, γ, τ."""
    encoder = encoder_factory(config.hidden)
    return {
        "actor_encoder_factory": encoder,
        "critic_encoder_factory": encoder,
        "gamma": config.gamma,
        "tau": config.tau,
    }


def make_d3rlpy_config(name: str, batch_size: int, options: dict[str, Any], **fields: Any) -> Any:
    """``d3rlpy.algos.<name>(batch_size=..., **fields, **options)``; ValueError names a config
    class or field d3rlpy does not have."""
    d3rlpy = import_d3rlpy()
    cls = getattr(d3rlpy.algos, name, None)
    if not (isinstance(cls, type) and name.endswith("Config")):
        known = sorted(n for n in dir(d3rlpy.algos) if n.endswith("Config") and n[0].isupper())
        raise ValueError(f"d3rlpy has no algorithm config {name!r}; known: {', '.join(known)}")
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise ValueError(f"{name} has no field(s) {unknown}")
    return cls(batch_size=batch_size, **{**fields, **options})


D3RLPY_PREFIX = "d3rlpy"
"""``d3rlpy:<ConfigClass>`` names any d3rlpy Q-learning algorithm as a learner."""


def d3rlpy_learner(config_name: str) -> tuple[type[Learner], Callable[[], LearnerConfig]]:
    """Implementation and preset of ``d3rlpy:<config_name>`` (d3rlpy's defaults)."""
    make_d3rlpy_config(config_name, 256, {})  # unknown names fail here, with the known ones
    return D3rlpyLearner, lambda: D3rlpyConfig(algo=config_name)
