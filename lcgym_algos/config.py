"""Learner configs and their resolution: defaults → preset → task file → given layers.

``resolve_config("lc-bc", "sweep", [("command line", {"steps": 100})])`` returns the config and,
for every flattened field path (``"critic.epochs"``), the layer that set it last::

    default     the config dataclass's field default
    preset      the registered variant's factory (e.g. lc-bc's batch 16 × 8)
    task file   lcgym_algos/configs/<task>.toml, section [<name>]
    <layer>     each given (name, mapping) layer, in order (protocol, config file, command line)
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import typing
from collections.abc import Mapping, Sequence
from importlib import resources
from typing import Any

import torch

from lcgym.core.task import get_task
from lcgym_algos.critics.base import CriticConfig
from lcgym_algos.registry import learner_spec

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
        lr: policy learning rate (the base rate of every optimizer's param groups).
        lr_schedule: ``"constant"`` or ``"cosine"`` (decay to 0 at the last update).
        warmup_steps: linear learning-rate warm-up over this many updates (either schedule).
        eval_every: evaluate every this many steps (0: only at the end, if an evaluator is given).
        checkpoint_every: write a resumable checkpoint every this many updates of the policy
            and of the critic (0: only at the end of each stage); needs a checkpoint folder.
        log_every: write a log row every this many steps.
        critic: the critic of the LC variants (None: plain BC/DP); trained on D_G, frozen.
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

    task: str = "boxclose"
    seed: int = 0
    device: str = "auto"
    epochs: float = 1001
    steps: int = 0
    batch_size: int = 128
    grad_accum: int = 1
    lr: float = 1e-3
    lr_schedule: str = "constant"
    warmup_steps: int = 0
    eval_every: int = 0
    checkpoint_every: int = 500
    log_every: int = 50
    critic: Any = None
    lc_weight: float = 0.0
    recompute_expert_loss: bool = False
    lc_group: int = 16
    lc_microbatches: int = 0

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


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


POSITIVE = frozenset(
    "batch_size grad_accum lr log_every projector_batch_size projector_grad_accum projector_lr "
    "finetune_projector_lr max_tokens tiny_hidden tiny_layers tiny_heads tiny_vocab "
    "diffusion_steps sample_steps kernel action_horizon obs_horizon pred_horizon".split()
)
"""Numeric fields (of any learner or critic config) that must be > 0; all others ≥ 0."""
FREE_TABLES = frozenset({"options"})
"""Dict fields whose entries are another library's settings (``D3rlpyConfig.options``)."""
FRACTIONS = {"holdout": (0.0, 1.0, False), "ema_max_decay": (0.0, 1.0, True)}
"""Fields in [low, high) (or [low, high] with the flag)."""


def config_changes(
    saved: Any, current: Any, prefix: str = "", ignore: frozenset[str] = frozenset()
) -> list[str]:
    """Fields whose value differs between a saved config (a record's, a checkpoint's) and the
    current one, as ``field: saved -> current``. Not changes: fields on one side only (added
    or retired since it was saved), the ``ignore`` fields, and sequences the current config
    leaves empty for the learner to fill in from the data (the saved one holds the filled
    value)."""
    if isinstance(saved, dict) and isinstance(current, dict):
        return [
            change
            for key in sorted((saved.keys() & current.keys()) - ignore)
            for change in config_changes(saved[key], current[key], f"{prefix}{key}.", ignore)
        ]
    if isinstance(current, list | tuple) and not current and isinstance(saved, list):
        return []
    if saved != current and not _same_value(saved, current):
        return [f"{prefix.rstrip('.')}: {saved!r} -> {current!r}"]
    return []


def _same_value(a: Any, b: Any) -> bool:
    # JSON turns tuples into lists and may write 1.0 as 1
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(
            x == y or _same_value(x, y) for x, y in zip(a, b, strict=True)
        )
    numbers = (int, float)
    return isinstance(a, numbers) and isinstance(b, numbers) and float(a) == float(b)


def check_config(config: Any) -> None:
    """Every numeric field finite and in range, every size tuple of positive integers, the
    critic's own checks (:meth:`CriticConfig.check`); a ValueError names the first field that
    is not."""
    if isinstance(getattr(config, "critic", None), CriticConfig):
        config.critic.check()
    for path, value in _values(config).items():
        name = path.rsplit(".", 1)[-1]
        if path.split(".")[0] in FREE_TABLES:  # checked by the library they configure
            continue
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            if not math.isfinite(value):
                raise ValueError(f"{path}={value!r}: must be finite")
            if name in FRACTIONS:
                low, high, closed = FRACTIONS[name]
                if not (low <= value < high or (closed and value == high)):
                    raise ValueError(
                        f"{path}={value!r}: must be in [{low:g}, {high:g}{']' if closed else ')'}"
                    )
            elif name in POSITIVE and value <= 0:
                raise ValueError(f"{path}={value!r}: must be positive")
            elif value < 0:
                raise ValueError(f"{path}={value!r}: must not be negative")
        elif isinstance(value, tuple) and any(
            isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value
        ):
            raise ValueError(f"{path}={value!r}: sizes must be positive integers")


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
) -> tuple[LearnerConfig, dict[str, str]]:
    """The config of learner ``name`` for ``task`` and the layer that set each field path.

    Layers apply in order: dataclass defaults, the registered preset, the task file, then each
    ``(layer name, overrides)`` of ``layers`` (nested mappings or dotted keys). A ``task`` key
    in a layer changes the task whose file is read (the last one wins).
    """
    spec = learner_spec(name)
    flat_layers = [(layer, flatten(values)) for layer, values in layers]
    for _, values in flat_layers:
        if "task" in values:
            task = values["task"]
    config = spec.make_config()
    base = type(config)()
    if config.critic is not None:
        base.critic = type(config.critic)()
    defaults, preset = _values(base), _values(config)
    sources = {
        path: "default" if defaults.get(path) == v else "preset" for path, v in preset.items()
    }
    task_name = get_task(task if task is not None else config.task).name
    apply_overrides(config, {"task": task_name})
    if task_name != base.task:
        sources["task"] = "task file"
    for layer, values in [("task file", task_defaults(task_name, name)), *flat_layers]:
        values = {k: v for k, v in values.items() if k != "task"}
        apply_overrides(config, values)
        sources.update(dict.fromkeys(values, layer))
    for layer, values in flat_layers:
        if "task" in values:
            sources["task"] = layer
    check_config(config)
    return config, sources


def format_config(config: LearnerConfig, sources: Mapping[str, str]) -> str:
    """One line per field: ``path = value  # layer`` (the ``--print-config`` output)."""
    lines = []
    for path, value in _values(config).items():
        lines.append(f"{path} = {value!r}  # {sources.get(path, 'default')}")
    return "\n".join(lines)


def make_config(name: str, **overrides: Any) -> LearnerConfig:
    """The default config of a registered learner with ``overrides`` applied."""
    return resolve_config(name, layers=[("overrides", overrides)])[0]
