"""The structured language label of one transition and the per-task label schema.

A :class:`Critique` holds the three components of the paper's labels (Sec. 4.2):
task progress ``<T>`` (a stage index), action optimality ``<A>`` (good/bad) and movement
guidance ``<M>`` (a tuple of :class:`Guidance` items, one per slot that fires). The
:class:`LabelSchema` of a task turns it into

* text, via seeded phrase pools (:meth:`LabelSchema.render`),
* categorical codes, one per classifier head (label-rules.md §10, used by LC-*-classifier),
* a scalar reward (used by LC-*-reward and the offline-RL baselines).

Label reward (documented mapping)::

    r = (+1 if <A> is good else -1) + progress(<T>)

where ``progress`` is the stage's declared progress in [0, 1] (0 for the first stage of a
task, 1 for the last; tasks whose stages are not ordered, such as Maze directions, use 0).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from lcgym.core.templates import (
    ALL_COMPONENTS,
    BAD_ACTION,
    DEFAULT_STYLE,
    DEGREE_WORDS,
    GOOD_ACTION,
    RECOMMEND,
    Fragment,
    Style,
    assemble,
    degree_bucket,
    lower_first,
    pick,
    upper_first,
)

ConnectiveKind = Literal["positive", "negative"]


@dataclass(frozen=True)
class Stage:
    """One task-progress stage: its name, sentence pool and progress value in [0, 1].

    ``good_reasons`` / ``bad_reasons``: optional reason clauses appended to a good / bad <A>
    sentence of this stage ("the action is good for the state, since {reason}.", PegInsert,
    label-rules §6); empty pools add none.
    """

    name: str
    sentences: tuple[str, ...]
    progress: float = 0.0
    good_reasons: tuple[str, ...] = ()
    bad_reasons: tuple[str, ...] = ()


@dataclass(frozen=True)
class AxisSlot:
    """A movement-guidance axis slot: classes ``absent``, ``+`` (residual ≥ 0), ``-``.

    The phrase is a recommend template (§1.5) with a direction word for the sign and a degree
    adverb from the magnitude bucket (0.01 / 0.03).
    """

    name: str
    positive: tuple[str, ...]
    negative: tuple[str, ...]
    templates: tuple[str, ...] = RECOMMEND

    @property
    def classes(self) -> tuple[str, ...]:
        return ("absent", self.positive[0], self.negative[0])

    def match(self, fragment: str) -> int:
        """Class of a rendered fragment of this slot (0 if it is not one)."""
        if not any(fragment.endswith(f" {w}.") for pool in DEGREE_WORDS for w in pool):
            return 0
        lowered = lower_first(fragment)
        if not any(lowered.startswith(t.split("{direction}")[0]) for t in self.templates):
            return 0  # another slot's templates ("you should pitch …" is not a translation)
        for value, words in ((1, self.positive), (2, self.negative)):
            if any(f" {word} " in f" {fragment} " for word in words):
                return value
        return 0

    def phrase(self, value: int, magnitude: float, rng: np.random.Generator) -> str:
        words = self.positive if value == 1 else self.negative
        direction = pick(words, rng)
        degree = pick(DEGREE_WORDS[degree_bucket(magnitude)], rng)
        return pick(self.templates, rng).format(direction=direction, degree=degree)


@dataclass(frozen=True)
class PhraseSlot:
    """A movement-guidance phrase family: class 0 is ``absent``, class k draws from pool k-1."""

    name: str
    names: tuple[str, ...]
    pools: tuple[tuple[str, ...], ...]

    def __post_init__(self) -> None:
        if len(self.names) != len(self.pools):
            raise ValueError(f"slot {self.name!r}: {len(self.names)} names for {len(self.pools)}")

    @property
    def classes(self) -> tuple[str, ...]:
        return ("absent", *self.names)

    def match(self, fragment: str) -> int:
        """Class of a rendered fragment of this slot (0 if it is not one)."""
        lowered = fragment[:1].lower() + fragment[1:]
        for value, pool in enumerate(self.pools, start=1):
            if any(lowered == p[:1].lower() + p[1:] for p in pool):
                return value
        return 0

    def phrase(self, value: int, magnitude: float, rng: np.random.Generator) -> str:
        del magnitude
        return pick(self.pools[value - 1], rng)


Slot = AxisSlot | PhraseSlot


@dataclass(frozen=True)
class Guidance:
    """One fired guidance slot: ``value`` ≥ 1 is the class index, ``magnitude`` the residual."""

    slot: str
    value: int
    magnitude: float = 0.0


@dataclass(frozen=True)
class ConnectiveRule:
    """Which connective pool precedes A and each guidance item (label-rules §2–§7 per task).

    ``m_*_first`` applies to the first guidance item, ``m_*_rest`` to the following ones.
    """

    a_good: ConnectiveKind = "positive"
    a_bad: ConnectiveKind = "negative"
    m_good_first: ConnectiveKind = "positive"
    m_good_rest: ConnectiveKind = "positive"
    m_bad_first: ConnectiveKind = "positive"
    m_bad_rest: ConnectiveKind = "positive"

    def before_action(self, optimal: bool) -> ConnectiveKind:
        return self.a_good if optimal else self.a_bad

    def before_guidance(self, optimal: bool, index: int) -> ConnectiveKind:
        if optimal:
            return self.m_good_first if index == 0 else self.m_good_rest
        return self.m_bad_first if index == 0 else self.m_bad_rest


@dataclass(frozen=True)
class Head:
    """One classifier head: its name, label component and class names."""

    name: str
    component: Literal["T", "A", "M"]
    classes: tuple[str, ...]


@dataclass(frozen=True)
class LabelSchema:
    """Everything a task declares about its labels: stages, pools, slots, connectives."""

    task: str
    stages: tuple[Stage, ...]
    slots: tuple[Slot, ...]
    connectives: ConnectiveRule = ConnectiveRule()
    good_action: tuple[str, ...] = GOOD_ACTION
    bad_action: tuple[str, ...] = BAD_ACTION
    reason_joiners: tuple[str, ...] = (", since ", " because ", ", as ")
    """How a stage's reason clause joins the <A> sentence (when the stage has reasons)."""
    override_slots: tuple[str, ...] = ()
    """Guidance slots whose phrase replaces <T> and the other <M> items when they fire: the
    label becomes ``A + C + phrase`` (Parking's crash label, label-rules §3). They are not
    classifier heads: such a label is coded as its stage, <A> bad and every <M> head absent
    (label-rules §10)."""

    def __post_init__(self) -> None:
        names = [s.name for s in self.slots]
        if len(set(names)) != len(names) or {"stage", "optimal"} & set(names):
            raise ValueError(f"slot names must be unique and not 'stage'/'optimal': {names}")
        unknown = set(self.override_slots) - set(names)
        if unknown:
            raise ValueError(f"override slots {sorted(unknown)} are not guidance slots")

    @property
    def heads(self) -> tuple[Head, ...]:
        """Classifier heads: stage, optimality, then one per guidance slot (§10)."""
        return (
            Head("stage", "T", tuple(s.name for s in self.stages)),
            Head("optimal", "A", ("bad", "good")),
            *(Head(s.name, "M", s.classes) for s in self.head_slots),
        )

    @property
    def head_slots(self) -> tuple[Slot, ...]:
        """The guidance slots that are classifier heads (all but the override slots)."""
        return tuple(s for s in self.slots if s.name not in self.override_slots)

    def slot(self, name: str) -> Slot:
        for slot in self.slots:
            if slot.name == name:
                return slot
        raise KeyError(f"task {self.task!r} has no guidance slot {name!r}")

    def critique(self, stage: int, optimal: bool, guidance: Sequence[Guidance] = ()) -> Critique:
        """Build a validated, text-less critique of this schema."""
        if not 0 <= stage < len(self.stages):
            raise ValueError(f"stage {stage} out of range for task {self.task!r}")
        order = {s.name: i for i, s in enumerate(self.slots)}
        for item in guidance:
            n_classes = len(self.slot(item.slot).classes)
            if not 1 <= item.value < n_classes:
                raise ValueError(f"slot {item.slot!r}: class {item.value} out of range")
        items = tuple(sorted(guidance, key=lambda g: order[g.slot]))
        return Critique(schema=self, stage=stage, optimal=bool(optimal), guidance=items)

    def fragments(self, critique: Critique, rng: np.random.Generator) -> list[Fragment]:
        """The T, A and M fragments of a critique, with their connective pools.

        When an override slot fires, only the A fragment and that slot's phrase are kept.
        """
        overrides = [g for g in critique.guidance if g.slot in self.override_slots]
        fragments = []
        if not overrides:
            fragments.append(Fragment("T", pick(self.stages[critique.stage].sentences, rng)))
        action = pick(self.good_action if critique.optimal else self.bad_action, rng)
        stage = self.stages[critique.stage]
        reasons = stage.good_reasons if critique.optimal else stage.bad_reasons
        if reasons:
            action = f"{action[:-1]}{pick(self.reason_joiners, rng)}{pick(reasons, rng)}."
        fragments.append(Fragment("A", action, self.connectives.before_action(critique.optimal)))
        for index, item in enumerate(overrides[:1] or critique.guidance):
            text = self.slot(item.slot).phrase(item.value, item.magnitude, rng)
            kind = self.connectives.before_guidance(critique.optimal, index)
            fragments.append(Fragment("M", text, kind))
        return fragments

    def parse(self, text: str) -> np.ndarray:
        """Codes of a label text rendered in the default style (inverse of :meth:`render`).

        Sentences are split at ". "; the first is matched against the stage pools, the second
        (after its connective) against the <A> pools, each further one against the guidance
        slots; a label that opens with <A> (an override slot fired) has stage ``-1``.
        Unrecognised parts give ``-1`` for stage/optimal and leave a slot absent, so the
        result can score generated critiques component by component.
        """
        sentences = [s.strip() for s in text.strip().split(". ") if s.strip()]
        sentences = [s if s.endswith(".") else s + "." for s in sentences]
        codes = np.zeros(len(self.heads), dtype=np.int64)
        codes[:2] = -1
        if not sentences:
            return codes
        for index, stage in enumerate(self.stages):
            if sentences[0] in stage.sentences:
                codes[0] = index
        rest = [s.split(", ", 1)[1] if ", " in s else s for s in sentences[1:]]
        first = self._strip_reason(lower_first(sentences[0]))
        if first in self.good_action or first in self.bad_action:  # an override label (no <T>)
            rest = [first, *rest]
        if rest:
            rest[0] = self._strip_reason(rest[0])
            if rest[0] in self.good_action:
                codes[1] = 1
            elif rest[0] in self.bad_action:
                codes[1] = 0
        for fragment in rest[1:]:
            for column, slot in enumerate(self.head_slots, start=2):
                value = slot.match(fragment)
                if value:
                    codes[column] = value
                    break
        return codes

    def restrict(self, text: str, components: str) -> str:
        """Label ``text`` (default style) with only the ``components`` fragments kept.

        The text-level form of relabelling with ``Style.make(components)``
        (:func:`lcgym.data.relabel.relabelled`) for data whose episodes are not at hand: the
        kept fragments and their connectives are those of ``text`` (each fragment's connective
        is drawn from its own pool, so dropping others leaves them valid); the first kept one
        is capitalised and loses its connective, as :func:`~lcgym.core.templates.assemble`
        renders it. A sentence is <T> if it is a stage sentence, <A> if it is an <A> pool's
        (reason clause aside), else <M>. ValueError when ``text`` is not in the default style.
        """
        keep = Style.make(components).components
        if keep == ALL_COMPONENTS:
            return text
        parts = self._fragments_of(text)
        if _join(parts) != text.strip():
            raise ValueError(f"label {text!r} is not in the default style; cannot keep parts")
        return _join([part for part in parts if part[0] in keep])

    def _fragments_of(self, text: str) -> list[tuple[str, str | None, str]]:
        """(component, connective or None, body) of each sentence of a default-style label."""
        sentences = [s.strip() for s in text.strip().split(". ") if s.strip()]
        sentences = [s if s.endswith(".") else s + "." for s in sentences]
        stage_sentences = {s for stage in self.stages for s in stage.sentences}
        actions = set(self.good_action) | set(self.bad_action)
        parts: list[tuple[str, str | None, str]] = []
        for index, sentence in enumerate(sentences):
            connective, body = None, sentence
            if index > 0 and ", " in sentence:
                connective, body = sentence.split(", ", 1)
            if body in stage_sentences:
                component = "T"
            elif self._strip_reason(lower_first(body)) in actions:
                component = "A"
            else:
                component = "M"
            parts.append((component, connective, body))
        return parts

    def _strip_reason(self, sentence: str) -> str:
        """An <A> sentence without its reason clause (what follows the first joiner)."""
        if not any(s.good_reasons or s.bad_reasons for s in self.stages):
            return sentence
        cuts = [sentence.find(j) for j in self.reason_joiners if j in sentence]
        return sentence[: min(cuts)] + "." if cuts else sentence

    def render(
        self, critique: Critique, rng: np.random.Generator, style: Style = DEFAULT_STYLE
    ) -> str:
        """Text of a critique; every random choice is drawn from ``rng``."""
        return assemble(self.fragments(critique, rng), rng, style, optimal=critique.optimal)


def _join(parts: Sequence[tuple[str, str | None, str]]) -> str:
    """Sentences (component, connective, body) joined as ``assemble`` does: the first
    capitalised without connective, each later one ``" {connective}, {body}"``."""
    out = []
    for index, (_, connective, body) in enumerate(parts):
        if index == 0:
            out.append(upper_first(body))
        else:
            out.append(f" {connective}, {lower_first(body)}" if connective else f" {body}")
    return "".join(out)


@dataclass(frozen=True)
class Critique:
    """The structured label of one transition (s_t, a_t, s_{t+1}).

    Attributes:
        schema: the task's label schema (vocabulary, heads, reward mapping).
        stage: <T>, index into ``schema.stages``.
        optimal: <A>, True if the action is judged good.
        guidance: <M>, the fired guidance slots in the schema's slot order.
        text: the rendered label (empty until rendered, see :meth:`with_text`).
    """

    schema: LabelSchema = field(repr=False)
    stage: int
    optimal: bool
    guidance: tuple[Guidance, ...] = ()
    text: str = ""

    @property
    def codes(self) -> np.ndarray:
        """Class index per head (int64, shape ``(len(schema.heads),)``); slot 0 = absent."""
        values = {g.slot: g.value for g in self.guidance}
        codes = [self.stage, int(self.optimal)]
        codes += [values.get(slot.name, 0) for slot in self.schema.head_slots]
        return np.asarray(codes, dtype=np.int64)

    @property
    def reward(self) -> float:
        """Scalar label reward: ±1 from <A> plus the <T> stage's progress in [0, 1]."""
        sign = 1.0 if self.optimal else -1.0
        return sign + float(self.schema.stages[self.stage].progress)

    def with_text(self, rng: np.random.Generator, style: Style = DEFAULT_STYLE) -> Critique:
        """A copy with ``text`` rendered from the schema's pools using ``rng``."""
        return Critique(
            self.schema,
            self.stage,
            self.optimal,
            self.guidance,
            self.schema.render(self, rng, style),
        )
