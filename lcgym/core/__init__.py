"""Task-independent core: critiques, templates, task registry and the label wrapper."""

from lcgym.core.critique import (
    AxisSlot,
    ConnectiveRule,
    Critique,
    Guidance,
    Head,
    LabelSchema,
    PhraseSlot,
    Stage,
)
from lcgym.core.task import (
    ActionOracle,
    Expert,
    InvalidActionError,
    Labeler,
    LabelRule,
    Task,
    Transition,
    TransitionLabeler,
    UnknownLabelRuleError,
    UnknownTaskError,
    canonical_name,
    get_task,
    list_tasks,
    register_task,
)
from lcgym.core.templates import Style
from lcgym.core.wrapper import LanguageLabelWrapper, language_rng, make_labelled_env

__all__ = [
    "ActionOracle",
    "AxisSlot",
    "ConnectiveRule",
    "Critique",
    "Expert",
    "Guidance",
    "Head",
    "InvalidActionError",
    "LabelRule",
    "LabelSchema",
    "Labeler",
    "LanguageLabelWrapper",
    "PhraseSlot",
    "Stage",
    "Style",
    "Task",
    "Transition",
    "TransitionLabeler",
    "UnknownLabelRuleError",
    "UnknownTaskError",
    "canonical_name",
    "get_task",
    "language_rng",
    "list_tasks",
    "make_labelled_env",
    "register_task",
]
