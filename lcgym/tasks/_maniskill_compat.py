"""Run ManiSkill3 on a machine without a render device (no GPU, no Vulkan driver).

``gym.make(..., sim_backend="cpu", render_backend="none")`` still fails with "failed to find a
rendering device": SAPIEN's URDF loader and actor builders construct
``sapien.render.RenderMaterial`` (and textures, cube maps) for every visual shape, and those
constructors need a device even when nothing is ever rendered. :func:`neutralise_rendering`
replaces the four constructors with inert stand-ins in ``sapien.render`` and in every loaded
``sapien*`` module that bound them by name. Physics is untouched; visuals become no-ops, so
such an env cannot render frames.

Applied only when constructing a real ``RenderMaterial`` fails for want of a device, and it
fails loudly (:class:`SapienLayoutError`) if a future SAPIEN renames the classes.
"""

from __future__ import annotations

import sys
from typing import Any

RENDER_CLASSES = ("RenderMaterial", "RenderTexture2D", "RenderTexture", "RenderCubemap")
NO_DEVICE = "failed to find a rendering device"


class SapienLayoutError(RuntimeError):
    """The installed SAPIEN does not have the render classes this shim replaces."""


class _Inert:
    """Accepts any construction arguments and attribute writes; every read gives ``None``."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        del args, kwargs

    def __getattr__(self, name: str) -> None:
        return None


_STANDINS = {name: type(name, (_Inert,), {"__module__": __name__}) for name in RENDER_CLASSES}


def has_render_device() -> bool:
    """Whether SAPIEN has a real render device here (False once the stand-ins are in place)."""
    import sapien.render

    if sapien.render.RenderMaterial is _STANDINS["RenderMaterial"]:
        return False
    try:
        sapien.render.RenderMaterial()
    except RuntimeError as err:
        if NO_DEVICE not in str(err):
            raise
        return False
    return True


def neutralise_rendering() -> bool:
    """Replace SAPIEN's render constructors by inert stand-ins when no device exists.

    Call it before the first ManiSkill env is built. Returns True if the stand-ins are in
    place (now or from an earlier call), False if a render device exists (nothing changed).
    """
    import sapien.render

    missing = [name for name in RENDER_CLASSES if not hasattr(sapien.render, name)]
    if missing:
        raise SapienLayoutError(
            f"sapien {getattr(sys.modules['sapien'], '__version__', '?')} has no "
            f"sapien.render.{', '.join(missing)}; lcgym's CPU shim needs updating"
        )
    if sapien.render.RenderMaterial is _STANDINS["RenderMaterial"]:
        return True
    if has_render_device():
        return False
    for module in list(sys.modules.values()):
        if not getattr(module, "__name__", "").startswith("sapien"):
            continue
        for name, standin in _STANDINS.items():
            if name in vars(module):
                setattr(module, name, standin)
    return True
