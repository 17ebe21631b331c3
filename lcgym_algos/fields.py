"""Config fields that declare their own constraints, and configs that check them (LeRobot style).

A field declares its rule beside its default::

    batch_size: int = positive(128)
    holdout: float = fraction(0.0)
    sampler: str = one_of("ddim", ("ddpm", "ddim"))

Undeclared fields follow the default rules: numbers finite and ≥ 0, tuples sizes (positive
integers), booleans and strings free. :meth:`Checked.check` checks every field against its rule
(nested configs with their own :meth:`~Checked.check`); a subclass adds its cross-field rules by
overriding it. A violation is a ValueError of one line naming the field path.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

RULE = "rule"
"""Key of a field's ``metadata`` that holds its :class:`Bound`, :class:`OneOf` or :data:`FREE`."""


@dataclasses.dataclass(frozen=True)
class Bound:
    """A finite number in [low, high) (``low_open``: (low, …; ``high_closed``: …, high])."""

    low: float = 0.0
    high: float = math.inf
    low_open: bool = False
    high_closed: bool = False

    def check(self, path: str, value: Any) -> None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return
        if not math.isfinite(value):
            raise ValueError(f"{path}={value!r}: must be finite")
        above = value > self.low if self.low_open else value >= self.low
        below = value <= self.high if self.high_closed else value < self.high
        if above and below:
            return
        if self.high == math.inf and self.low == 0:
            rule = "be positive" if self.low_open else "not be negative"
            raise ValueError(f"{path}={value!r}: must {rule}")
        left, right = "(" if self.low_open else "[", "]" if self.high_closed else ")"
        raise ValueError(f"{path}={value!r}: must be in {left}{self.low:g}, {self.high:g}{right}")


@dataclasses.dataclass(frozen=True)
class OneOf:
    """A value among ``choices``."""

    choices: tuple[Any, ...]

    def check(self, path: str, value: Any) -> None:
        if value not in self.choices:
            raise ValueError(
                f"{path}={value!r}: must be one of {', '.join(map(repr, self.choices))}"
            )


FREE = "free"
"""The rule of a table whose entries are another library's settings (checked by it):
``dataclasses.field(default_factory=dict, metadata={RULE: FREE})``."""
NON_NEGATIVE = Bound()
POSITIVE = Bound(low_open=True)


def positive(default: Any) -> Any:
    """A number field that must be > 0."""
    return dataclasses.field(default=default, metadata={RULE: POSITIVE})


def fraction(default: float, closed: bool = False) -> Any:
    """A number field in [0, 1) (``closed``: [0, 1])."""
    return dataclasses.field(default=default, metadata={RULE: Bound(0.0, 1.0, high_closed=closed)})


def one_of(default: Any, choices: Sequence[Any]) -> Any:
    """A field whose value is one of ``choices``."""
    return dataclasses.field(default=default, metadata={RULE: OneOf(tuple(choices))})


def check_value(path: str, value: Any, rule: Any) -> None:
    """``value`` of field ``path`` against its declared ``rule`` (None: the default rules)."""
    if rule == FREE:
        return
    if rule is not None:
        rule.check(path, value)
    elif isinstance(value, int | float):
        NON_NEGATIVE.check(path, value)
    elif isinstance(value, tuple) and any(
        isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value
    ):
        raise ValueError(f"{path}={value!r}: sizes must be positive integers")


def field_names(cls: type) -> frozenset[str]:
    """The field names of config dataclass ``cls``."""
    return frozenset(f.name for f in dataclasses.fields(cls))


class Checked:
    """Mixin of a config dataclass that checks its fields against their declared rules."""

    def check(self, prefix: str = "") -> None:
        """Every field against its rule, nested configs by their own :meth:`check` (paths
        ``prefix`` + name); subclasses extend it with cross-field rules."""
        for field in dataclasses.fields(self):  # type: ignore[arg-type]
            value = getattr(self, field.name)
            path = prefix + field.name
            if isinstance(value, Checked):
                value.check(f"{path}.")
            else:
                check_value(path, value, field.metadata.get(RULE))
