"""Learners by name, each with its metadata (family, display order, data needs, tiny config,
pairings in the results tables, the log key of its imitation term).

Built-in learners register in :mod:`lcgym_algos.learners` (imported with the package);
third-party packages register through the entry-point group ``lcgym_algos.learners`` (each
entry point is a callable that calls :func:`register_learner`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from lcgym_algos.base import Learner
    from lcgym_algos.config import LearnerConfig

ENTRY_POINT_GROUP = "lcgym_algos.learners"

FAMILIES = ("BC", "DP", "offline-RL", "IL baseline")
"""Learner families, in table order (results are ranked within a family)."""

TABLES = ("il", "offline-rl", "mixed")
"""The paper's results tables a learner appears in: ``il`` (Table 1, imitation from suboptimal
demonstrations), ``offline-rl`` (Table 3, offline RL on label rewards, beside LC-BC / LC-DP) and
``mixed`` (Table 4, Table 1's learners with a pseudo-expert D_E taken from D_G)."""

DATA_KINDS = ("expert", "general", "dataset")
"""What a learner trains on: D_E batches, D_G batches, or the whole dataset (D_G with next_obs,
terminals, timeouts and label rewards) for offline RL."""


class UnknownLearnerError(KeyError):
    """An algorithm name that no module or entry point registered."""

    def __str__(self) -> str:
        return str(self.args[0])


@dataclasses.dataclass(frozen=True)
class LearnerSpec:
    """A registry entry.

    Attributes:
        name: the algorithm name (``"lc-bc"``).
        learner_cls: the implementation.
        make_config: factory of the preset config (before task file and overrides).
        family: one of :data:`FAMILIES`.
        order: display order in tables and plots (ties break by name).
        data: the data it trains on, a subset of :data:`DATA_KINDS` (D_G is always used for the
            normalizer; ``"general"`` here means the learner or its critic trains on D_G).
        tiny: overrides of a tiny config that fits in a test (seconds on one CPU thread).
        tables: the results tables it is a row of, a subset of :data:`TABLES`.
        baseline: the learner its row is paired against in Table 1 (same seeds): its family's
            critic-free learner; None for a learner that is itself the reference.
        rivals: learners it is also paired against in Table 1, method against method (the
            paper's "language > reward": LC-BC against LC-BC-reward and -classifier).
        offline_rl_baseline: the LC learner its row is paired against in Table 3; None: none.
        imitation_loss: the log key of its imitation term, which falls on any data (the
            shared learner tests watch it; a critique or discriminator term need not fall).
    """

    name: str
    learner_cls: type[Learner]
    make_config: Callable[[], LearnerConfig]
    family: str
    order: int
    data: tuple[str, ...]
    tiny: Mapping[str, Any]
    tables: tuple[str, ...] = ("il",)
    baseline: str | None = None
    rivals: tuple[str, ...] = ()
    offline_rl_baseline: str | None = None
    imitation_loss: str | None = None

    def require(self, field: str) -> Any:
        """The metadata ``field``; ValueError naming the learner when it declares none."""
        value = getattr(self, field)
        if value is None or value == ():
            raise ValueError(f"learner {self.name!r} declares no {field} in its registration")
        return value


_REGISTRY: dict[str, LearnerSpec] = {}
_PREFIXES: dict[
    str, tuple[Callable[[str], tuple[type, Callable[[], Any]]], str, int, str | None]
] = {}


def register_prefix(
    prefix: str,
    resolve: Callable[[str], tuple[type[Learner], Callable[[], LearnerConfig]]],
    *,
    family: str,
    order: int = 1000,
    offline_rl_baseline: str | None = None,
) -> None:
    """Names ``<prefix>:<rest>`` resolve on first use: ``resolve(rest)`` gives the class and
    preset factory of ``d3rlpy:IQLConfig``-style names. They work wherever a name does
    (:func:`learner_spec`, ``make_learner``, the bench) but are not listed by
    :func:`available_learners` (which lists what is registered)."""
    _PREFIXES[prefix] = (resolve, family, order, offline_rl_baseline)


def register_learner(
    name: str,
    learner_cls: type[Learner],
    make_config: Callable[[], LearnerConfig],
    *,
    family: str = "BC",
    order: int = 1000,
    data: tuple[str, ...] | None = None,
    tiny: Mapping[str, Any] | None = None,
    tables: tuple[str, ...] | None = None,
    baseline: str | None = None,
    rivals: tuple[str, ...] = (),
    offline_rl_baseline: str | None = None,
    imitation_loss: str | None = None,
) -> LearnerSpec:
    """Register ``name`` → implementation, preset-config factory and metadata.

    ``data`` defaults to the class's ``data_needs`` plus ``"general"`` when the preset has a
    critic (critics train on D_G); ``tables`` to ``("offline-rl",)`` for the offline-RL family
    and ``("il", "mixed")`` otherwise.
    """
    spec = make_spec(name, learner_cls, make_config, family, order, data, tiny, tables)
    spec = dataclasses.replace(
        spec,
        baseline=baseline,
        rivals=tuple(rivals),
        offline_rl_baseline=offline_rl_baseline,
        imitation_loss=imitation_loss,
    )
    if name == baseline or name == offline_rl_baseline or name in spec.rivals:
        raise ValueError(f"learner {name!r} is paired against itself")
    _REGISTRY[name] = spec
    return spec


def make_spec(
    name: str,
    learner_cls: type[Learner],
    make_config: Callable[[], LearnerConfig],
    family: str = "BC",
    order: int = 1000,
    data: tuple[str, ...] | None = None,
    tiny: Mapping[str, Any] | None = None,
    tables: tuple[str, ...] | None = None,
) -> LearnerSpec:
    """The checked :class:`LearnerSpec` of :func:`register_learner`'s arguments."""
    if family not in FAMILIES:
        raise ValueError(f"unknown family {family!r}; known: {', '.join(FAMILIES)}")
    if data is None:
        needs = set(learner_cls.data_needs)
        if getattr(make_config(), "critic", None) is not None:  # an LC learner's critic
            needs.add("general")
        data = tuple(k for k in DATA_KINDS if k in needs)
    unknown = set(data) - set(DATA_KINDS)
    if unknown:
        raise ValueError(f"unknown data kinds {sorted(unknown)}; known: {', '.join(DATA_KINDS)}")
    if tables is None:
        tables = ("offline-rl",) if family == "offline-RL" else ("il", "mixed")
    if set(tables) - set(TABLES):
        raise ValueError(f"unknown tables {sorted(set(tables) - set(TABLES))}; known: {TABLES}")
    return LearnerSpec(
        name, learner_cls, make_config, family, order, data, dict(tiny or {}), tuple(tables)
    )


_RESOLVED: dict[str, LearnerSpec] = {}
"""``<prefix>:<rest>`` specs resolved so far: usable by name, not listed as registered."""


def _load_entry_points() -> None:
    for entry in entry_points(group=ENTRY_POINT_GROUP):
        entry.load()()


def learner_specs(family: str | None = None) -> list[LearnerSpec]:
    """Registered learners (of ``family``, if given) in display order."""
    _load_entry_points()
    specs = sorted(_REGISTRY.values(), key=lambda s: (FAMILIES.index(s.family), s.order, s.name))
    return [s for s in specs if family is None or s.family == family]


def available_learners() -> list[str]:
    """Registered names, sorted alphabetically."""
    return sorted(s.name for s in learner_specs())


def display_order() -> list[str]:
    """Registered names in table order (family, then ``order``)."""
    return [s.name for s in learner_specs()]


def learner_spec(name: str) -> LearnerSpec:
    """The registry entry of ``name``; :class:`UnknownLearnerError` names the known ones."""
    if name not in _REGISTRY:
        _load_entry_points()
    if name in _RESOLVED:
        return _RESOLVED[name]
    prefix, _, rest = name.partition(":")
    if name not in _REGISTRY and rest and prefix in _PREFIXES:
        resolve, family, order, offline_rl_baseline = _PREFIXES[prefix]
        try:
            learner_cls, make_config = resolve(rest)
        except (ValueError, ImportError) as err:
            raise UnknownLearnerError(f"unknown algorithm {name!r}: {err}") from None
        # by name only: the registered list stays the registry's
        spec = make_spec(name, learner_cls, make_config, family, order)
        _RESOLVED[name] = dataclasses.replace(spec, offline_rl_baseline=offline_rl_baseline)
        return _RESOLVED[name]
    if name not in _REGISTRY:
        raise UnknownLearnerError(
            f"unknown algorithm {name!r}; available: {', '.join(available_learners())}"
            + "".join(f", {p}:<name>" for p in sorted(_PREFIXES))
        )
    return _REGISTRY[name]


def family_of(name: str) -> str:
    """The family of a registered learner (``"BC"``, ``"DP"``, ...)."""
    return learner_spec(name).family
