"""Task modules; importing this package imports every module in it, which registers its tasks.

Adding a task needs no list edited here: a new module ``lcgym/tasks/<family>.py`` that calls
:func:`lcgym.core.register_task` is found and imported.
"""

import importlib
import pkgutil

__all__ = sorted(
    info.name for info in pkgutil.iter_modules(__path__) if not info.name.startswith("_")
)

for _name in __all__:
    importlib.import_module(f"{__name__}.{_name}")
