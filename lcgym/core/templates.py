"""Phrase pools, connectives, degree buckets and the label assembler.

A label is assembled as ``T + C + A + (C + M)*`` (label-rules.md §1.3): a task-progress
sentence, a connective, an action-optimality fragment, then one connective + fragment per
movement-guidance item. Every choice is drawn from a dedicated, seeded
:class:`numpy.random.Generator` (never a global RNG), so the same seed gives the same text.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

Component = Literal["T", "A", "M"]
ALL_COMPONENTS: frozenset[str] = frozenset("TAM")

POSITIVE: tuple[str, ...] = ("Also", "Moreover", "Furthermore", "Plus")
"""Positive connectives (§1.3); rendered as ``" Also, "``."""
NEGATIVE: tuple[str, ...] = ("However", "But", "Yet", "Even so")
"""Negative connectives (§1.3); rendered as ``" However, "``."""

GOOD_ACTION: tuple[str, ...] = tuple(
    f"the action is {w} for the state."
    for w in ("helpful", "good", "right", "useful", "working", "correct", "good")
)
"""Shared good <A> pool (§1.4); "good" appears twice, so it is drawn with weight 2/7."""
BAD_ACTION: tuple[str, ...] = tuple(
    f"the action is {w} for the state."
    for w in ("not good", "not right", "not helpful", "not useful", "not working", "bad", "wrong")
)
"""Shared bad <A> pool (§1.4)."""

RECOMMEND: tuple[str, ...] = (
    "move {direction} {degree}.",
    "please move {direction} {degree}.",
    "you should move {direction} {degree}.",
    "make a move {direction} {degree}.",
    "you need to move {direction} {degree}.",
    "take a move {direction} {degree}.",
)
"""Axis recommendation templates (§1.5)."""

DEGREE_THRESHOLDS: tuple[float, float] = (0.01, 0.03)
DEGREE_WORDS: tuple[tuple[str, ...], ...] = (
    ("slowly", "softly", "gently"),
    ("steadily", "calmly", "gradually"),
    ("firmly", "quickly", "strongly"),
)


def degree_bucket(magnitude: float) -> int:
    """Degree bucket of an absolute residual ``d`` (§1.5): 0 if d < 0.01, 1 if d < 0.03, else 2."""
    d = abs(float(magnitude))
    if d < DEGREE_THRESHOLDS[0]:
        return 0
    if d < DEGREE_THRESHOLDS[1]:
        return 1
    return 2


# Verbose paraphrase mode (the paper's "mu_g-verbose" ablation): the same semantic content
# wrapped in diverse, human-like framings.
VERBOSE_FRAMES: dict[str, tuple[str, ...]] = {
    "T": (
        "{}",
        "Looking at where things stand, {}",
        "At this point in the task, {}",
        "It seems like the next step is clear: {}",
        "From what I can see, {}",
    ),
    "A": (
        "I would say {}",
        "honestly, {}",
        "as far as I can tell, {}",
        "judging by what just happened, {}",
    ),
    "M": (
        "{}",
        "just remember: {}",
        "a suggestion: {}",
        "if I were you, I would keep this in mind: {}",
    ),
}
VERBOSE_CONNECTIVES: dict[str, tuple[str, ...]] = {
    "positive": ("On top of that", "What's more", "In addition", "And"),
    "negative": ("That said", "Still", "On the other hand", "Having said that"),
}
VERBOSE_CLOSINGS: dict[bool, tuple[str, ...]] = {
    True: ("Keep up the good work!", "Nice, keep going like this.", "You are on the right track."),
    False: ("Let's adjust the approach here.", "Try to correct that next time.", "Let's fix this."),
}


def pick(pool: Sequence[str], rng: np.random.Generator) -> str:
    """Uniform choice from a pool (duplicates count twice), drawn from ``rng``."""
    return pool[int(rng.integers(len(pool)))]


def lower_first(text: str) -> str:
    """Lower-case the first letter (a fragment after a connective, §1.3)."""
    return text[:1].lower() + text[1:] if text else text


def upper_first(text: str) -> str:
    """Upper-case the first letter (the first fragment of a label)."""
    return text[:1].upper() + text[1:] if text else text


@dataclass(frozen=True)
class Fragment:
    """One piece of a label before connectives are drawn.

    Attributes:
        component: which label component it belongs to (``"T"``, ``"A"`` or ``"M"``).
        text: the sentence, already rendered (ends with a period).
        connective: ``"positive"`` or ``"negative"``: the pool of the connective placed
            before this fragment (ignored when it ends up first).
    """

    component: Component
    text: str
    connective: Literal["positive", "negative"] = "positive"


@dataclass(frozen=True)
class Style:
    """How a structured critique is rendered.

    Attributes:
        components: which of T/A/M to keep (any non-empty subset; ablations of the paper's
            Table "compositional ablation").
        verbose: the verbose paraphrase mode (same content, diverse human-like phrasing).
    """

    components: frozenset[str] = ALL_COMPONENTS
    verbose: bool = False

    @classmethod
    def make(cls, components: Iterable[str] | str = "TAM", verbose: bool = False) -> Style:
        """Build a style, validating the component subset."""
        comps = frozenset(components)
        unknown = comps - ALL_COMPONENTS
        if unknown or not comps:
            raise ValueError(
                f"components must be a non-empty subset of 'TAM', got {sorted(comps)!r}"
            )
        return cls(components=comps, verbose=verbose)


DEFAULT_STYLE = Style()


def assemble(
    fragments: Sequence[Fragment],
    rng: np.random.Generator,
    style: Style = DEFAULT_STYLE,
    optimal: bool | None = None,
) -> str:
    """Join fragments into one label: ``F_1 + C + F_2 + C + F_3 ...`` (label-rules §1.3).

    Fragments whose component is not in ``style.components`` are dropped; the first kept
    fragment is capitalised and carries no connective; every later one gets a connective
    from its pool (leading space, trailing ``", "``) and a lower-case first letter.
    """
    kept = [f for f in fragments if f.component in style.components]
    parts: list[str] = []
    for index, fragment in enumerate(kept):
        text = fragment.text
        if style.verbose:
            text = pick(VERBOSE_FRAMES[fragment.component], rng).format(lower_first(text))
        if index == 0:
            parts.append(upper_first(text))
            continue
        pool = (
            VERBOSE_CONNECTIVES[fragment.connective]
            if style.verbose
            else (POSITIVE if fragment.connective == "positive" else NEGATIVE)
        )
        parts.append(f" {pick(pool, rng)}, {lower_first(text)}")
    if style.verbose and optimal is not None and "A" in style.components:
        parts.append(" " + pick(VERBOSE_CLOSINGS[optimal], rng))
    return "".join(parts)
