"""lcgym: environments that critique every step in structured language, and their datasets.

``import lcgym`` registers the Gymnasium ids ``lcgym/<Task>-v0``::

    import gymnasium, lcgym
    env = gymnasium.make("lcgym/BoxClose-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(info["expert_action"])
    info["critique"]  # "You should fetch the lid. Also, the action is good for the state. Yet, ..."
"""

from lcgym import tasks
from lcgym.core import (
    Critique,
    InvalidActionError,
    LanguageLabelWrapper,
    Task,
    Transition,
    UnknownTaskError,
    get_task,
    list_tasks,
    make_labelled_env,
)

__version__ = "0.1.0"

__all__ = [
    "Critique",
    "InvalidActionError",
    "LanguageLabelWrapper",
    "Task",
    "Transition",
    "UnknownTaskError",
    "__version__",
    "get_task",
    "list_tasks",
    "make_labelled_env",
    "tasks",
]
