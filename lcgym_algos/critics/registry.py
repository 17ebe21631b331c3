"""Critic kinds by name, each with its config, builder and critic-report hooks.

Built-in critics register in their own modules (:mod:`.reward`, :mod:`.classifier`,
:mod:`.captioner`, imported with :mod:`lcgym_algos.critics`); third-party packages register
through the entry-point group ``lcgym_algos.critics`` (each entry point is a callable that calls
:func:`register_critic`). A learner uses a critic when its preset config has one
(:func:`learners_using`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

from lcgym_algos.registry import learner_specs

if TYPE_CHECKING:
    import torch

    from lcgym.core.task import Task
    from lcgym_algos.critics.base import Critic, CriticConfig, FeatureFn, Targets
    from lcgym_algos.data import TransitionData

ENTRY_POINT_GROUP = "lcgym_algos.critics"

BuildFn = Callable[
    ["CriticConfig", "Task", list[str], "torch.Generator", dict[str, Any], "FeatureFn | None"],
    "Critic",
]
"""(config, task, D_G labels, generator, extra state, task features or None) → the untrained
critic; ``extra`` is :meth:`Critic.extra_state` of a saved critic (empty for a new one)."""
ScoresFn = Callable[
    ["Critic", "torch.Tensor", "torch.Tensor", "TransitionData", "Task", int, int], dict[str, Any]
]
"""(critic, normalised obs (N, O), normalised action (N, A), the held-out rows, task, rows per
call, generation cap) → the report's predictions, NumPy arrays: ``a_score`` and ``a_pred``
(N,), optional ``t_pred`` (N,), ``m_pred`` (N, M) and ``a_rows`` (N,) bool (the rows the <A>
score covers; default all), and any keys its ``held_out_extra`` reads. Runs under no_grad."""
HeldOutExtraFn = Callable[[dict[str, Any], "TransitionData", "Task"], dict[str, Any]]
"""(scores, the held-out rows, task) → keys appended to the report's ``held_out`` block."""
LossTokensFn = Callable[["Targets"], "torch.Tensor"]
"""Critic targets of N rows → (N,) float factor turning ℓ into a summed NLL in nats (the
captioner's token count): the report adds ``loss_rise_nats`` per σ."""


class UnknownCriticError(ValueError):
    """A critic kind that no module or entry point registered."""


@dataclasses.dataclass(frozen=True)
class CriticSpec:
    """A registry entry.

    Attributes:
        kind: the name (``"reward"``), the config's ``kind``.
        config_cls: its config class (``config_cls.kind == kind``).
        build: makes the untrained critic (:data:`BuildFn`).
        scores: the critic report's held-out predictions (:data:`ScoresFn`).
        held_out_extra: optional extra held-out metrics (:data:`HeldOutExtraFn`), e.g. the
            captioner's generated-text accuracy.
        loss_tokens: optional ℓ → nats factor (:data:`LossTokensFn`).
    """

    kind: str
    config_cls: type[CriticConfig]
    build: BuildFn
    scores: ScoresFn
    held_out_extra: HeldOutExtraFn | None = None
    loss_tokens: LossTokensFn | None = None


_REGISTRY: dict[str, CriticSpec] = {}


def register_critic(
    kind: str,
    config_cls: type[CriticConfig],
    build: BuildFn,
    *,
    scores: ScoresFn,
    held_out_extra: HeldOutExtraFn | None = None,
    loss_tokens: LossTokensFn | None = None,
) -> CriticSpec:
    """Register critic ``kind``: its config class, builder and report hooks."""
    if config_cls.kind != kind:
        raise ValueError(
            f"critic kind {kind!r}: {config_cls.__name__}.kind is {config_cls.kind!r}; "
            "they must match"
        )
    spec = CriticSpec(kind, config_cls, build, scores, held_out_extra, loss_tokens)
    _REGISTRY[kind] = spec
    return spec


def _load_entry_points() -> None:
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        entry.load()()


def critic_kinds() -> list[str]:
    """Registered critic kinds, sorted."""
    _load_entry_points()
    return sorted(_REGISTRY)


def critic_spec(kind: str) -> CriticSpec:
    """The registry entry of ``kind``; :class:`UnknownCriticError` names the known ones."""
    if kind not in _REGISTRY:
        _load_entry_points()
    if kind not in _REGISTRY:
        raise UnknownCriticError(
            f"unknown critic kind {kind!r}; available: {', '.join(sorted(_REGISTRY))}"
        )
    return _REGISTRY[kind]


def learners_using(kind: str) -> list[str]:
    """Registered learners (display order) whose preset config has a critic of ``kind``."""
    critic_spec(kind)
    return [
        s.name
        for s in learner_specs()
        if (critic := getattr(s.make_config(), "critic", None)) is not None and critic.kind == kind
    ]
