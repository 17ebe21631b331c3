"""The learner API shared by every algorithm (d3rlpy style).

A learner is a config dataclass (documented fields, registered by name) plus a small
implementation::

    learner = make_learner("lc-bc", task="boxclose", steps=2000)
    learner.fit(expert_data, general_data, evaluator=..., checkpoint_dir="runs/x")
    actions = learner.predict(obs)          # (O,) -> (A,) or (B, O) -> (B, A)
    learner.save("model/"); same = load_learner("model/")

Third-party packages register learners through the entry-point group ``lcgym_algos.learners``
(each entry point is a callable that calls :func:`register_learner`).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import time
import tomllib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator
from importlib import resources
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from tqdm.auto import tqdm

from lcgym.core.task import get_task
from lcgym_algos.critics import Critic, critic_from_state, critic_state, make_critic
from lcgym_algos.critique import CritiqueTerm
from lcgym_algos.data import Normalizer, TransitionData

CONFIG_VERSION = 1
"""Bumped whenever a saved config would load into a different model; checked by ``load``."""

ENTRY_POINT_GROUP = "lcgym_algos.learners"

Evaluator = Callable[["Learner"], dict[str, float]]


def resolve_device(device: str) -> torch.device:
    """``"auto"`` → CUDA when available, else CPU."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


@dataclasses.dataclass
class LearnerConfig:
    """Fields every learner has.

    Attributes:
        task: task name; fixes observation/action dims and the action box.
        seed: seeds the torch generator of initialisation, batches and noise.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ...
        epochs: policy epochs over D_E (the paper's unit); used when ``steps`` is 0.
        steps: policy optimizer updates; 0 derives them from ``epochs``.
        batch_size: samples per forward pass.
        grad_accum: forward passes per optimizer update (effective batch = product).
        lr: policy learning rate.
        eval_every: evaluate every this many steps (0: only at the end, if an evaluator is given).
        checkpoint_every: write a resumable checkpoint every this many steps (0: never).
        log_every: write a log row every this many steps.
        critic: the critic of the LC variants (None: plain BC/DP); trained on D_G, frozen.
        lc_weight: λ of L + λ L_LC.
        recompute_expert_loss: evaluate the critic at the expert action every batch instead of
            caching it once (same loss, slower; kept for checking).
    """

    task: str = "boxclose"
    seed: int = 0
    device: str = "auto"
    epochs: float = 1001
    steps: int = 0
    batch_size: int = 128
    grad_accum: int = 1
    lr: float = 1e-3
    eval_every: int = 0
    checkpoint_every: int = 0
    log_every: int = 50
    critic: Any = None
    lc_weight: float = 0.0
    recompute_expert_loss: bool = False

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


class UnknownLearnerError(KeyError):
    """An algorithm name that no module or entry point registered."""

    def __str__(self) -> str:
        return str(self.args[0])


_REGISTRY: dict[str, tuple[type[Learner], Callable[[], LearnerConfig]]] = {}


def register_learner(
    name: str, learner_cls: type[Learner], make_config: Callable[[], LearnerConfig]
) -> None:
    """Register ``name`` → (implementation, default-config factory)."""
    _REGISTRY[name] = (learner_cls, make_config)


def _load_entry_points() -> None:
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        entry.load()()


def available_learners() -> list[str]:
    import lcgym_algos.learners  # noqa: F401  (registers the built-in learners)

    _load_entry_points()
    return sorted(_REGISTRY)


def _apply_overrides(config: Any, overrides: dict[str, Any]) -> Any:
    """Set fields, with ``"critic.steps"``-style keys reaching nested config dataclasses."""
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        names = {f.name for f in dataclasses.fields(config)}
        if head not in names:
            raise ValueError(
                f"{type(config).__name__} has no field {head!r}; fields: {sorted(names)}"
            )
        if rest:
            _apply_overrides(getattr(config, head), {rest: value})
        else:
            current = getattr(config, head)
            if isinstance(current, tuple) and isinstance(value, list):
                value = tuple(value)
            setattr(config, head, value)
    return config


CRITIC_STREAM = 0xC217
"""Spawn key of the critic's random stream (separate from the policy's)."""


def critic_seed(seed: int) -> int:
    """Seed of the critic generator of a learner seeded with ``seed``."""
    return int(np.random.SeedSequence([int(seed), CRITIC_STREAM]).generate_state(1)[0])


def make_config(name: str, **overrides: Any) -> LearnerConfig:
    """The default config of a registered learner with ``overrides`` applied."""
    if name not in available_learners():
        raise UnknownLearnerError(
            f"unknown algorithm {name!r}; available: {', '.join(available_learners())}"
        )
    config = _REGISTRY[name][1]()
    if "task" in overrides:
        overrides = {**overrides, "task": get_task(overrides["task"]).name}
    task = overrides.get("task", config.task)
    _apply_overrides(config, {"task": task, **task_defaults(task, name)})
    return _apply_overrides(config, overrides)


def task_defaults(task: str, name: str) -> dict[str, Any]:
    """Per-task hyperparameters of learner ``name`` from ``lcgym_algos/configs/<task>.toml``."""
    resource = resources.files("lcgym_algos") / "configs" / f"{get_task(task).name}.toml"
    if not resource.is_file():
        return {}
    return _flatten(tomllib.loads(resource.read_text()).get(name, {}))


def make_learner(name: str, **overrides: Any) -> Learner:
    """A fresh learner of algorithm ``name`` (e.g. ``"lc-bc"``) with config overrides."""
    config = make_config(name, **overrides)
    return _REGISTRY[name][0](config, name=name)


def check_batch(name: str, *tensors: torch.Tensor) -> None:
    """Raise ``FloatingPointError`` if a training batch holds NaN or inf."""
    for tensor in tensors:
        if not torch.isfinite(tensor).all():
            raise FloatingPointError(f"{name}: NaN or inf in a training batch")


class Learner(ABC):
    """Base class: training loop, checkpoints, logging, predict, save/load."""

    config_cls: ClassVar[type[LearnerConfig]] = LearnerConfig

    def __init__(self, config: LearnerConfig, name: str) -> None:
        self.config = config
        self.name = name
        self.task = get_task(config.task)
        self.device = resolve_device(config.device)
        self.generator = torch.Generator().manual_seed(config.seed)
        self.critic_generator = torch.Generator().manual_seed(critic_seed(config.seed))
        self.normalizer: Normalizer | None = None
        self.critic: Critic | None = None
        self.critique: CritiqueTerm | None = None
        self.step = 0
        self.history: list[dict[str, float]] = []

    # ------------------------------------------------------------------ to implement
    @abstractmethod
    def build(self, obs_dim: int, act_dim: int) -> None:
        """Create networks and optimizers (called once the data dims are known)."""

    @abstractmethod
    def modules(self) -> dict[str, torch.nn.Module]:
        """Modules whose state is saved (besides the normalizer)."""

    @abstractmethod
    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        """Optimizers whose state a checkpoint restores."""

    @abstractmethod
    def update(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Losses of one forward pass (``"loss"`` is backpropagated)."""

    @abstractmethod
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """Normalized actions (B, A) for normalized observations (B, O)."""

    def train_critic(self, general: TransitionData, progress: bool) -> None:
        """Train the configured critic on D_G and freeze it.

        The critic draws from its own generator, so the policy's initialisation and batch order
        are the same whether the critic is trained here or loaded (and the same as the
        critic-free learner of the same family and seed: paired comparisons).
        """
        assert self.normalizer is not None and self.config.critic is not None
        self.critic = make_critic(
            self.config.critic, self.task.name, general.labels, self.critic_generator
        )
        self.critic.to(self.device)
        self.critic.fit(general, self.normalizer, self.critic_generator, progress)
        self.critic.freeze()

    # ------------------------------------------------------------------ API
    def create(self, obs_dim: int | None = None, act_dim: int | None = None) -> Learner:
        """Build the networks for the task's dims on the configured device."""
        self.build(obs_dim or self.task.obs_dim, act_dim or self.task.act_dim)
        for module in self.modules().values():
            module.to(self.device)
        return self

    def _batches(self, data: TransitionData) -> Iterator[dict[str, torch.Tensor]]:
        n = len(data)
        size = min(self.config.batch_size, n)
        while True:
            order = torch.randperm(n, generator=self.generator)
            for start in range(0, n - size + 1, size):
                index = order[start : start + size]
                yield {"index": index, **self.batch_tensors(data, index)}

    def total_steps(self, n_expert: int) -> int:
        """``config.steps``, or the optimizer updates of ``config.epochs`` over D_E."""
        if self.config.steps > 0:
            return self.config.steps
        per_update = self.config.batch_size * self.config.grad_accum
        return max(1, math.ceil(self.config.epochs * n_expert / per_update))

    def batch_tensors(self, data: TransitionData, index: torch.Tensor) -> dict[str, torch.Tensor]:
        """Normalized obs/action tensors of a batch, on the device."""
        assert self.normalizer is not None
        obs = self.normalizer.obs(data.obs[index].to(self.device))
        action = self.normalizer.action(data.action[index].to(self.device))
        check_batch(self.name, obs, action)
        return {"obs": obs, "action": action}

    def fit(
        self,
        expert: TransitionData,
        general: TransitionData | None = None,
        steps: int | None = None,
        epochs: float | None = None,
        evaluator: Evaluator | None = None,
        logger: TrainLogger | None = None,
        checkpoint_dir: str | Path | None = None,
        progress: bool = True,
    ) -> list[dict[str, float]]:
        """Train on D_E (and critics on D_G); resumes from ``checkpoint_dir`` if it holds one.

        The length is ``steps`` updates, else ``epochs`` over D_E, else the config's.
        Returns the log rows (step, losses, evaluation metrics).
        """
        general = general if general is not None else expert
        if expert.task != self.task.name or general.task != self.task.name:
            raise ValueError(
                f"{self.name} is configured for task {self.task.name!r} but got data of "
                f"{expert.task!r}/{general.task!r}"
            )
        for data in (expert, general):
            if (data.obs_dim, data.act_dim) != (self.task.obs_dim, self.task.act_dim):
                raise ValueError(
                    f"data dims (obs {data.obs_dim}, act {data.act_dim}) do not match task "
                    f"{self.task.name!r} (obs {self.task.obs_dim}, act {self.task.act_dim})"
                )
        if steps is None and epochs is not None:
            per_update = self.config.batch_size * self.config.grad_accum
            steps = max(1, math.ceil(epochs * len(expert) / per_update))
        total = steps if steps is not None else self.total_steps(len(expert))
        checkpoint = Path(checkpoint_dir) / "checkpoint.pt" if checkpoint_dir else None
        if self.normalizer is None:
            self.normalizer = Normalizer.fit(general).to(self.device)
            self.create()
        if checkpoint is not None and checkpoint.exists():
            self._restore(checkpoint)
        if self.config.critic is not None:
            if self.critic is None:
                self.train_critic(general, progress)
                if checkpoint is not None:
                    self._checkpoint(checkpoint)
            assert self.critic is not None and self.normalizer is not None
            self.critique = CritiqueTerm(
                self.critic, expert, self.normalizer, self.config.recompute_expert_loss
            )
        batches = self._batches(expert)
        for module in self.modules().values():
            module.train()
        bar = tqdm(total=total, initial=self.step, desc=self.name, disable=not progress)
        started = time.perf_counter()
        while self.step < total:
            for optimizer in self.optimizers().values():
                optimizer.zero_grad(set_to_none=True)
            sums: dict[str, float] = {}
            for _ in range(self.config.grad_accum):
                losses = self.update(next(batches))
                (losses["loss"] / self.config.grad_accum).backward()
                for key, value in losses.items():
                    sums[key] = sums.get(key, 0.0) + float(value.detach()) / self.config.grad_accum
            for optimizer in self.optimizers().values():
                optimizer.step()
            self.step += 1
            bar.update(1)
            row: dict[str, float] | None = None
            if self.step % self.config.log_every == 0 or self.step == total:
                row = {"step": self.step, **sums, "time": time.perf_counter() - started}
            evaluate = evaluator is not None and (
                self.step == total
                or (self.config.eval_every and self.step % self.config.eval_every == 0)
            )
            if evaluate:
                row = row or {"step": self.step, **sums}
                row.update(evaluator(self))
                for module in self.modules().values():
                    module.train()
            if row is not None:
                self.history.append(row)
                if logger is not None:
                    logger.log(row)
                bar.set_postfix(loss=f"{sums['loss']:.4f}")
            if checkpoint is not None and (
                self.step == total
                or (self.config.checkpoint_every and self.step % self.config.checkpoint_every == 0)
            ):
                self._checkpoint(checkpoint)
        bar.close()
        for module in self.modules().values():
            module.eval()
        return self.history

    def session(self, n_envs: int) -> Any:
        """Per-env acting state for evaluation (stateless by default)."""
        from lcgym_algos.evaluation import StatelessSession

        return StatelessSession(self, n_envs)

    @torch.no_grad()
    def predict(self, obs: Any) -> np.ndarray:
        """Actions in env units for one observation (O,) or a batch (B, O)."""
        if self.normalizer is None:
            raise RuntimeError(f"{self.name}: fit() or load() before predict()")
        array = np.asarray(obs, dtype=np.float32)
        single = array.ndim == 1
        batch = array[None] if single else array
        if batch.ndim != 2 or batch.shape[1] != self.task.obs_dim:
            raise ValueError(
                f"{self.name} expects observations of shape ({self.task.obs_dim},) or "
                f"(B, {self.task.obs_dim}), got {array.shape}"
            )
        for module in self.modules().values():
            module.eval()
        obs_n = self.normalizer.obs(torch.as_tensor(batch, device=self.device))
        actions = self.normalizer.unaction(self.act(obs_n).clamp(-1.0, 1.0)).cpu().numpy()
        return actions[0] if single else actions

    # ------------------------------------------------------------------ persistence
    def _state(self) -> dict[str, Any]:
        assert self.normalizer is not None
        state: dict[str, Any] = {
            "modules": {k: m.state_dict() for k, m in self.modules().items()},
            "normalizer": self.normalizer.state_dict(),
        }
        if self.critic is not None:
            state["critic"] = critic_state(self.critic)
        return state

    def save(self, directory: str | Path) -> Path:
        """Write ``config.json`` (with version) and ``model.pt`` (weights + normalizer)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        meta = {
            "config_version": CONFIG_VERSION,
            "algorithm": self.name,
            "config": self.config.to_dict(),
            "step": self.step,
        }
        (directory / "config.json").write_text(json.dumps(meta, indent=1))
        tmp = directory / "model.pt.tmp"
        torch.save(self._state(), tmp)
        tmp.replace(directory / "model.pt")
        return directory

    def _load_state(self, state: dict[str, Any]) -> None:
        self.normalizer = Normalizer(self.task.obs_dim, self.task.act_dim)
        self.normalizer.load_state_dict(state["normalizer"])
        self.normalizer.to(self.device)
        self.create()
        for key, module in self.modules().items():
            module.load_state_dict(state["modules"][key])
        if "critic" in state and self.config.critic is not None:
            self.critic = critic_from_state(
                self.config.critic, self.task.name, state["critic"], self.device
            )

    def _checkpoint(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        state = {
            **self._state(),
            "optimizers": {k: o.state_dict() for k, o in self.optimizers().items()},
            "step": self.step,
            "history": self.history,
            "generator": self.generator.get_state(),
            "config": self.config.to_dict(),
        }
        tmp = path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(path)

    def _restore(self, path: Path) -> None:
        state = torch.load(path, map_location=self.device, weights_only=False)
        if state["config"] != self.config.to_dict():
            raise ValueError(f"checkpoint {path} was written with a different config")
        self._load_state(state)
        for key, optimizer in self.optimizers().items():
            optimizer.load_state_dict(state["optimizers"][key])
        self.step = int(state["step"])
        self.history = list(state["history"])
        self.generator.set_state(state["generator"])


def load_learner(directory: str | Path, device: str | None = None) -> Learner:
    """Restore a learner saved with :meth:`Learner.save` (config, weights, normalizer)."""
    directory = Path(directory)
    meta_path = directory / "config.json"
    if not meta_path.exists():
        raise FileNotFoundError(f"no saved learner in {directory} (config.json missing)")
    meta = json.loads(meta_path.read_text())
    version = meta.get("config_version")
    if version != CONFIG_VERSION:
        raise ValueError(
            f"{directory} was saved with config version {version}; this lcgym_algos reads "
            f"version {CONFIG_VERSION}. Re-train or load it with the lcgym_algos that wrote it."
        )
    config = dict(meta["config"])
    if device is not None:
        config["device"] = device
    learner = make_learner(meta["algorithm"], **_flatten(config))
    state = torch.load(directory / "model.pt", map_location=learner.device, weights_only=False)
    learner._load_state(state)
    learner.step = int(meta.get("step", 0))
    for module in learner.modules().values():
        module.eval()
    return learner


def _flatten(config: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in config.items():
        if isinstance(value, dict):
            flat.update(_flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


class TrainLogger:
    """Log rows to ``<dir>/log.csv`` (rewritten with the union of columns) and TensorBoard.

    An existing ``log.csv`` is read back, so a resumed run keeps one continuous log.
    """

    def __init__(self, directory: str | Path, tensorboard: bool = True) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.csv_path = self.directory / "log.csv"
        self.rows: list[dict[str, Any]] = []
        if self.csv_path.exists():
            with open(self.csv_path, newline="") as file:
                self.rows = [dict(r) for r in csv.DictReader(file)]
        self._writer = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                SummaryWriter = None
            if SummaryWriter is not None:
                self._writer = SummaryWriter(str(self.directory / "tb"))

    def log(self, row: dict[str, float]) -> None:
        self.rows = [r for r in self.rows if int(float(r["step"])) < row["step"]] + [row]
        fields = list(dict.fromkeys(k for r in self.rows for k in r))
        tmp = self.csv_path.with_suffix(".tmp")
        with open(tmp, "w", newline="") as file:
            writer = csv.DictWriter(file, fieldnames=fields)
            writer.writeheader()
            writer.writerows(self.rows)
        tmp.replace(self.csv_path)
        if self._writer is not None:
            for key, value in row.items():
                if key != "step":
                    self._writer.add_scalar(key, value, int(row["step"]))
            self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
