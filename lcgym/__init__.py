"""lcgym: environments that critique every step in structured language, and their datasets.

``import lcgym`` registers the Gymnasium ids ``lcgym/<Task>-v0``::

    import gymnasium, lcgym
    env = gymnasium.make("lcgym/BoxClose-v0")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(info["expert_action"])
    info["critique"]  # "You should fetch the lid. Furthermore, the action is good for the state."
"""

from lcgym import tasks
from lcgym.core import (
    Critique,
    LanguageLabelWrapper,
    Task,
    UnknownTaskError,
    get_task,
    list_tasks,
    make_labelled_env,
)

__version__ = "0.1.0"

__all__ = [
    "Critique",
    "LanguageLabelWrapper",
    "Task",
    "UnknownTaskError",
    "__version__",
    "get_task",
    "list_tasks",
    "make_labelled_env",
    "tasks",
]
