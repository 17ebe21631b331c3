"""Record the documentation gallery: one expert rollout per registered task as a GIF with the
critique of each step under its frame (``lcgym play --record``), into ``docs/gallery/``.

    python scripts/make_gallery.py [--out docs/gallery] [--models runs/gallery]

With ``--models DIR``, every ``DIR/<task>`` (or ``DIR/<task>/model``, where
``lcgym train --out DIR/<task>`` saves it) folder written by ``Learner.save`` is recorded too
(``<task>_learned.gif``). Long episodes keep every k-th step so each GIF stays near 40 frames.
Tasks whose env cannot render here (no ``rgb_array`` render mode, or no device for its renderer:
PegInsert's SAPIEN needs Vulkan, ``make render-deps`` on a CPU-only Debian 12) are skipped with
a note.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import gymnasium as gym

from lcgym.cli import main as lcgym
from lcgym.core.task import list_tasks
from lcgym.utils import RenderDeviceError

FRAMES = 40
"""About this many frames per GIF."""


def record(task: str, out: Path, model: Path | None = None) -> None:
    horizon = next(t.horizon for t in list_tasks() if t.name == task)
    stride = max(1, math.ceil(horizon / FRAMES / 2))  # experts finish in about half the horizon
    who = ["--model", str(model)] if model else ["--task", task]
    name = f"{task}_{'learned' if model else 'expert'}.gif"
    argv = ["play", *who, "--seed", "0", "--stride", str(stride), "--fps", "6"]
    lcgym([*argv, "--record", str(out / name)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/gallery", help="folder of the GIFs")
    parser.add_argument("--models", help="folder with one saved learner per task (optional)")
    args = parser.parse_args()
    out = Path(args.out)
    for task in list_tasks():
        env = gym.make(task.env_id)
        renders = "rgb_array" in env.metadata.get("render_modes", [])
        env.close()
        if not renders:
            print(f"{task.name}: skipped (its env has no rgb_array render mode here)")
            continue
        try:
            gym.make(task.env_id, render_mode="rgb_array").close()
        except RenderDeviceError as err:
            print(f"{task.name}: skipped ({err})")
            continue
        record(task.name, out)
        if not args.models:
            continue
        for model in (Path(args.models) / task.name, Path(args.models) / task.name / "model"):
            if (model / "config.json").exists():
                record(task.name, out, model)
                break


if __name__ == "__main__":
    main()
