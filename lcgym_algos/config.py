"""Learner configs and their resolution: defaults → preset → task file → given layers.

``resolve_config("lc-bc", "sweep", [("command line", {"steps": 100})])`` returns the learner's
config (:class:`LearnerConfig` subclass: the algorithm's fields, with :class:`CritiqueConfig`'s
on the LC learners), the run's :class:`RunSettings` and, for every flattened field path
(``"critic.epochs"``), the layer that set it last::

    default     the config dataclass's field default
    preset      the registered variant's factory (e.g. lc-bc's batch 16 × 8)
    task file   lcgym_algos/configs/<task>.toml, section [<name>]
    <layer>     each given (name, mapping) layer, in order (protocol, config file, command line)

Each config checks its own fields (:mod:`lcgym_algos.fields`: rules declared on the fields,
cross-field rules in ``check``); a field of another learner is refused naming those that take it.
"""

from __future__ import annotations

import dataclasses
import tomllib
import typing
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym_algos.critics.base import CriticConfig
from lcgym_algos.fields import Checked, field_names, one_of, positive
from lcgym_algos.registry import learner_spec, learner_specs
from lcgym_algos.schedule import SCHEDULES

CONFIG_VERSION = 1
"""Bumped whenever a saved config would load into a different model; checked by ``load``."""


def resolve_device(device: str) -> torch.device:
    """``"auto"`` → CUDA when available, else CPU; a device this machine lacks: ValueError."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        resolved = torch.device(device)
    except RuntimeError:
        raise ValueError(
            f"device={device!r}: not a device ('auto', 'cpu', 'cuda', 'cuda:1', ...)"
        ) from None
    if resolved.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if (resolved.index or 0) >= count:
            raise ValueError(
                f"device={device!r}: this machine has {count} CUDA device(s); "
                "use device='cpu' or device='auto'"
            )
    return resolved


@dataclasses.dataclass
class LearnerConfig(Checked):
    """Fields every learner has (its algorithm's; the run's are :class:`RunSettings`).

    Attributes:
        task: task name; fixes observation/action dims and the action box.
        seed: seeds the torch generator of initialisation, batches and noise.
        device: ``"auto"``, ``"cpu"``, ``"cuda"``, ...
        batch_size: samples per forward pass.
        grad_accum: forward passes per optimizer update (effective batch = product).
        lr: policy learning rate (the base rate of every optimizer's param groups).
        lr_schedule: ``"constant"`` or ``"cosine"`` (decay to 0 at the last update).
        warmup_steps: linear learning-rate warm-up over this many updates (either schedule).
    """

    task: str = "boxclose"
    seed: int = 0
    device: str = "auto"
    batch_size: int = positive(128)
    grad_accum: int = positive(1)
    lr: float = positive(1e-3)
    lr_schedule: str = one_of("constant", SCHEDULES)
    warmup_steps: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


@dataclasses.dataclass
class CritiqueConfig(Checked):
    """The critique of the LC learners (mixed into their configs, e.g. :class:`LCBCConfig`).

    Attributes:
        critic: the critic config; trained on D_G, then frozen.
        lc_weight: λ of L + λ L_LC.
        recompute_expert_loss: evaluate the critic at the expert action every batch instead of
            caching it once (same loss, slower; kept for checking).
        lc_group: samples per critique hinge, the paper's micro-batch (16): L_LC is the mean
            over groups of ``lc_group`` consecutive samples of a forward pass of
            [E_g ℓ(π_θ) − sg(E_g ℓ(π_E))]_+ (``lcgym_algos.critique``). With the paper's
            batch 16 × ``grad_accum`` it is one group per pass (the paper's loss); 0 is one
            hinge over the whole forward batch.
        lc_microbatches: m, how many of a forward pass's groups the critique scores (the
            first m; the batch is a random draw, so they are a random subset); 0 = all. The
            policy loss (L_BC / L_DP) always uses the whole batch. m < all is an unbiased
            estimate of the per-group loss and its gradient with more variance, at m/G of the
            critic's cost. Counted per forward pass: per update when ``grad_accum`` is 1.
    """

    critic: Any = None
    lc_weight: float = 0.0
    recompute_expert_loss: bool = False
    lc_group: int = 16
    lc_microbatches: int = 0

    def check(self, prefix: str = "") -> None:
        """Also: there is a critic (a learner without one is the plain BC / DP)."""
        if not isinstance(self.critic, CriticConfig):
            raise ValueError(
                f"{prefix}critic={self.critic!r}: an LC learner needs a critic config "
                "(the critic-free learner is plain bc / dp)"
            )
        super().check(prefix)


def critic_of(config: LearnerConfig) -> CriticConfig | None:
    """The critic config of an LC learner's config; None for a learner without critique."""
    return config.critic if isinstance(config, CritiqueConfig) else None


@dataclasses.dataclass
class RunSettings(Checked):
    """Settings of a training run, not of the algorithm: its length, evaluations, checkpoints
    and log rows. Resolved by the same layers and user keys as the learner's fields
    (``make_learner("bc", steps=100)``); stored flat beside them in saved configs.

    Attributes:
        epochs: policy epochs over the learner's ``epoch_data`` (the paper's unit); used when
            ``steps`` is 0.
        steps: policy optimizer updates; 0 derives them from ``epochs``.
        eval_every: evaluate every this many steps (0: only at the end, if an evaluator is given).
        checkpoint_every: write a resumable checkpoint every this many updates of the policy
            and of the critic (0: only at the end of each stage); needs a checkpoint folder.
        log_every: write a log row every this many steps.
    """

    epochs: float = 1001
    steps: int = 0
    eval_every: int = 0
    checkpoint_every: int = 500
    log_every: int = positive(50)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


RUN_FIELDS = field_names(RunSettings)
"""User keys of the run settings (the rest are the learner config's)."""


def config_record(config: LearnerConfig, run: RunSettings) -> dict[str, Any]:
    """The learner config and run settings as one flat mapping (saved models, checkpoints,
    bench records; the layout of records written before they were split)."""
    return {**config.to_dict(), **run.to_dict()}


def record_overrides(name: str, record: Mapping[str, Any]) -> dict[str, Any]:
    """A saved :func:`config_record` of learner ``name`` as dotted override keys; a critique
    setting that learners without critique carried before they lost it is dropped."""
    flat = flatten(record)
    if critic_of(learner_spec(name).make_config()) is None:
        retired = field_names(CritiqueConfig)
        flat = {k: v for k, v in flat.items() if k.split(".")[0] not in retired}
    return flat


def flatten(config: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested mappings → dotted keys: ``{"critic": {"lr": 1}}`` → ``{"critic.lr": 1}``."""
    flat: dict[str, Any] = {}
    for key, value in config.items():
        if isinstance(value, Mapping):
            flat.update(flatten(value, f"{prefix}{key}."))
        else:
            flat[f"{prefix}{key}"] = value
    return flat


def apply_overrides(config: Any, overrides: Mapping[str, Any]) -> Any:
    """Set fields, with ``"critic.steps"``-style keys reaching nested config dataclasses."""
    for key, value in overrides.items():
        head, _, rest = key.partition(".")
        names = {f.name for f in dataclasses.fields(config)}
        if head not in names:
            raise ValueError(
                f"{type(config).__name__} has no field {head!r}; fields: {sorted(names)}"
            )
        kind = typing.get_type_hints(type(config)).get(head, Any)
        if rest:
            nested = getattr(config, head)
            if isinstance(nested, dict):  # a free-form table (e.g. a library's options)
                setattr(config, head, {**nested, rest: value})
                continue
            if not dataclasses.is_dataclass(nested):
                raise ValueError(
                    f"{key!r}: {type(config).__name__}.{head} is {nested!r}, not a config "
                    f"with fields (a {head}.* key applies only where there is a {head})"
                )
            apply_overrides(nested, {rest: value})
        else:
            setattr(config, head, _typed(key, kind, value))
    return config


def _typed(key: str, kind: Any, value: Any) -> Any:
    """``value`` checked against the field's declared type ``kind`` (ValueError naming ``key``);
    lists become tuples, integral floats of int fields ints; other values are kept as given."""

    def bad(expected: str) -> ValueError:
        return ValueError(f"{key}={value!r}: expected {expected}, got {type(value).__name__}")

    origin = typing.get_origin(kind) or kind
    if kind is bool:
        if not isinstance(value, bool):
            raise bad("True or False")
    elif kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad("an integer")
    elif kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad("a number")
    elif kind is str:
        if not isinstance(value, str):
            raise bad("a string (quote it: key='text')")
    elif origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise bad("a list, e.g. (64, 64)")
        value = tuple(value)
    elif origin is dict:
        if not isinstance(value, Mapping):
            raise bad("a table, e.g. {expectile = 0.8}")
        value = dict(value)
    return value


def config_changes(
    saved: Any,
    current: Any,
    prefix: str = "",
    ignore: frozenset[str] = frozenset(),
    defaults: Any = None,
) -> list[str]:
    """Fields whose value differs between a saved config (a record's, a checkpoint's) and the
    current one, as ``field: saved -> current``. A field the saved config lacks (added since
    it was saved) ran as its default in ``defaults`` (a mapping shaped like ``current``), so
    it is a change when the current value is not that default; without ``defaults`` fields on
    one side only are not changes, nor are retired fields, the ``ignore`` fields, and sequences
    the current config leaves empty for the learner to fill in from the data (the saved one
    holds the filled value)."""
    if isinstance(saved, dict) and isinstance(current, dict):
        nested = defaults if isinstance(defaults, dict) else {}
        changes = [
            change
            for key in sorted((saved.keys() & current.keys()) - ignore)
            for change in config_changes(
                saved[key], current[key], f"{prefix}{key}.", ignore, nested.get(key)
            )
        ]
        for key in sorted((current.keys() - saved.keys() - ignore) & nested.keys()):
            if config_changes(nested[key], current[key]):
                changes.append(f"{prefix}{key}: (absent, default {nested[key]!r}) -> "
                               f"{current[key]!r}")  # fmt: skip
        return sorted(changes)
    if isinstance(current, list | tuple) and not current and isinstance(saved, list):
        return []
    if saved != current and not _same_value(saved, current):
        return [f"{prefix.rstrip('.')}: {saved!r} -> {current!r}"]
    return []


def default_record(name: str) -> dict[str, Any]:
    """The :func:`config_record` of learner ``name``'s dataclass defaults (its critic's too):
    what a field added after a record was saved did for that record."""
    return config_record(_dataclass_defaults(learner_spec(name).make_config()), RunSettings())


def _dataclass_defaults(config: LearnerConfig) -> LearnerConfig:
    """``config``'s class with every field at its default, its critic's too."""
    base = type(config)()
    critic = critic_of(config)
    if critic is not None:
        base.critic = type(critic)()  # type: ignore[attr-defined]
    return base


def _same_value(a: Any, b: Any) -> bool:
    # JSON turns tuples into lists and may write 1.0 as 1
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(
            x == y or _same_value(x, y) for x, y in zip(a, b, strict=True)
        )
    numbers = (int, float)
    return isinstance(a, numbers) and isinstance(b, numbers) and float(a) == float(b)


def task_defaults(task: str, name: str) -> dict[str, Any]:
    """Per-task hyperparameters of learner ``name`` from ``lcgym_algos/configs/<task>.toml``."""
    resource = resources.files("lcgym_algos") / "configs" / f"{get_task(task).name}.toml"
    if not resource.is_file():
        return {}
    return flatten(tomllib.loads(resource.read_text()).get(name, {}))


def _values(config: Any) -> dict[str, Any]:
    return flatten(dataclasses.asdict(config))


def resolve_config(
    name: str,
    task: str | None = None,
    layers: Sequence[tuple[str, Mapping[str, Any]]] = (),
) -> tuple[LearnerConfig, RunSettings, dict[str, str]]:
    """The config of learner ``name`` for ``task``, its run settings and the layer that set
    each field path.

    Layers apply in order: dataclass defaults, the registered preset, the task file, then each
    ``(layer name, overrides)`` of ``layers`` (nested mappings or dotted keys; a run setting's
    key sets the run settings, any other the learner's field). A ``task`` key in a layer
    changes the task whose file is read (the last one wins).
    """
    spec = learner_spec(name)
    flat_layers = [(layer, flatten(values)) for layer, values in layers]
    for _, values in flat_layers:
        if "task" in values:
            task = values["task"]
    config, run = spec.make_config(), RunSettings()
    clash = field_names(type(config)) & RUN_FIELDS
    if clash:
        raise ValueError(
            f"{type(config).__name__} declares run settings {sorted(clash)} as its own fields; "
            "they belong to RunSettings"
        )
    base = _dataclass_defaults(config)
    defaults, preset = _values(base), _values(config)
    sources = {
        path: "default" if defaults.get(path) == v else "preset" for path, v in preset.items()
    }
    sources.update(dict.fromkeys(_values(run), "default"))
    task_name = get_task(task if task is not None else config.task).name
    apply_overrides(config, {"task": task_name})
    if task_name != base.task:
        sources["task"] = "task file"
    for layer, values in [("task file", task_defaults(task_name, name)), *flat_layers]:
        values = {k: v for k, v in values.items() if k != "task"}
        for key, value in values.items():
            head = key.partition(".")[0]
            if head not in RUN_FIELDS and head not in field_names(type(config)):
                raise ValueError(f"{key}={value!r}: {unknown_field(name, head)}")
            apply_overrides(run if head in RUN_FIELDS else config, {key: value})
        sources.update(dict.fromkeys(values, layer))
    for layer, values in flat_layers:
        if "task" in values:
            sources["task"] = layer
    config.check()
    run.check()
    return config, run, sources


def unknown_field(name: str, field: str) -> str:
    """Why learner ``name`` refuses ``field``: the learners that take it, else its fields."""
    takers = [s.name for s in learner_specs() if field in field_names(type(s.make_config()))]
    if takers:
        return f"{name} has no field {field!r} (a field of {', '.join(takers)})"
    config = type(learner_spec(name).make_config())
    known = sorted(field_names(config) | RUN_FIELDS)
    return f"{name} has no field {field!r}; fields: {', '.join(known)}"


def format_config(config: LearnerConfig, run: RunSettings, sources: Mapping[str, str]) -> str:
    """One line per field: ``path = value  # layer`` (the ``--print-config`` output)."""
    lines = []
    for path, value in {**_values(config), **_values(run)}.items():
        lines.append(f"{path} = {value!r}  # {sources.get(path, 'default')}")
    return "\n".join(lines)


def make_config(name: str, **overrides: Any) -> LearnerConfig:
    """The default config of a registered learner with ``overrides`` applied (run settings
    among them are checked; they belong to the run, :func:`resolve_config`'s second value)."""
    return resolve_config(name, layers=[("overrides", overrides)])[0]
