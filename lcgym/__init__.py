"""lcgym: environments that critique every step in structured language, and their datasets.

``import lcgym`` registers the Gymnasium ids ``lcgym/<Task>-v0``::

    import gymnasium, lcgym
    env = gymnasium.make("lcgym/BoxClose-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(info["expert_action"])
    info["critique"]  # "You should fetch the lid. Also, the action is good for the state. Yet, ..."

A new task is a ``Task`` (env factory, expert, ``TransitionLabeler``, ``LabelSchema`` of
``Stage`` / ``Guidance`` / ``PhraseSlot`` heads, optional ``ActionOracle``) passed to
``register_task``; docs/tutorials/new_task.md walks through one.

Rendering on a server: with no display (``$DISPLAY`` unset) and no ``$MUJOCO_GL`` set before
``import lcgym``, lcgym sets ``MUJOCO_GL=egl`` (headless OpenGL through Mesa or a GPU driver),
so ``env.render()`` works without a window system; set ``MUJOCO_GL`` yourself (``glfw``,
``osmesa``) to choose otherwise. It must be set before MuJoCo is first imported.
"""

import os
import sys


def headless_gl_default() -> str | None:
    """Set ``MUJOCO_GL=egl`` on a Linux machine without a display unless it is set; returns
    the value in effect."""
    if "MUJOCO_GL" not in os.environ and sys.platform.startswith("linux"):
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            os.environ["MUJOCO_GL"] = "egl"
    return os.environ.get("MUJOCO_GL")


headless_gl_default()

from lcgym import tasks  # noqa: E402  (after the GL default: MuJoCo reads it on import)
from lcgym.core import (  # noqa: E402
    ActionOracle,
    AxisSlot,
    Critique,
    Expert,
    Guidance,
    Head,
    InvalidActionError,
    Labeler,
    LabelRule,
    LabelSchema,
    LanguageLabelWrapper,
    PhraseSlot,
    Stage,
    Task,
    Transition,
    TransitionLabeler,
    UnknownLabelRuleError,
    UnknownTaskError,
    get_task,
    list_tasks,
    make_labelled_env,
    register_task,
)

__version__ = "0.1.0"

_LAZY_SUBMODULES = ("data",)
"""Subpackages imported on first attribute access (``lcgym.data.to_arrays`` after ``import
lcgym``), so that ``import lcgym`` stays light: no Minari or h5py until data is used."""


def __getattr__(name: str):  # PEP 562
    if name in _LAZY_SUBMODULES:
        import importlib

        return importlib.import_module(f"lcgym.{name}")
    raise AttributeError(f"module 'lcgym' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY_SUBMODULES))


__all__ = [
    "ActionOracle",
    "AxisSlot",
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
    "Task",
    "Transition",
    "TransitionLabeler",
    "UnknownLabelRuleError",
    "UnknownTaskError",
    "__version__",
    "get_task",
    "headless_gl_default",
    "list_tasks",
    "make_labelled_env",
    "register_task",
    "tasks",
]
