"""LPB-Offline's test-time refinement on one trained model: success with and without it, and
what it does to the actions.

    # a bench run's checkpoint (copy it before the run ends: the runner deletes it);
    # --finish trains it on to the run's last update, so the weights are the record's
    python studies/lpb_refinement.py seed0.ckpt/checkpoint.pt --root data/minari --finish
    # or a saved learner: lcgym train --algo lpb-offline ... --out RUN; RUN/model
    python studies/lpb_refinement.py RUN/model --root data/minari --episodes 200

Success: the same weights evaluated at each ``--refine-steps`` on the same env seeds (the
held-out evaluation seeds), with the per-episode paired difference to the plain DP
(``refine_steps = 0``) and its 95% normal interval.

Actions, on ``--rows`` random D_E rows (their observation histories; the same DP sample with
and without refinement): how far the refinement moves the first executed action, whether it
moves it toward the expert's action, and the barrier min_i ‖f(s, a) − s^E_i‖² (normalised
units) of the expert's, the DP's, the refined and the zero action — the barrier rewards any
action whose predicted next state lies near *some* expert state, so it is the measure of
whether standing still scores as well as the expert's progress.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
from pathlib import Path
from typing import Any

import torch

from lcgym.cli import add_root_argument, run_command
from lcgym_algos import evaluate, load_task_data
from lcgym_algos.api import load_learner, make_learner
from lcgym_algos.config import flatten
from lcgym_algos.lpb import LPBLearner


def load(path: str, root: str | None = None, finish: bool = False) -> LPBLearner:
    """A saved LPB-Offline learner (folder) or a bench/fit checkpoint (``checkpoint.pt``);
    ``finish``: train a checkpoint on to its last update first (a bit-identical resume, so
    the weights are those of the run's record)."""
    if Path(path).is_dir():
        learner = load_learner(path)
    else:
        state = torch.load(path, map_location="cpu", weights_only=False)
        learner = make_learner("lpb-offline", **flatten(dict(state["config"])))
        if finish:
            with tempfile.TemporaryDirectory() as scratch:
                shutil.copy(path, Path(scratch) / "checkpoint.pt")
                expert = load_task_data(learner.task.name, "expert", root)
                general = load_task_data(learner.task.name, "general", root)
                learner.fit(expert, general, checkpoint_dir=scratch, progress=False)
        else:
            learner.load_state(state)
            learner.step = int(state["step"])
        for module in learner.modules().values():
            module.eval()
    if not isinstance(learner, LPBLearner):
        raise ValueError(f"{path} is not an LPB-Offline learner")
    return learner


def success_by_refinement(
    learner: LPBLearner, steps: list[int], episodes: int
) -> list[dict[str, float]]:
    """Success at each refinement length on the same env seeds; paired Δ to ``steps[0]``."""
    rows, first = [], None
    for k in steps:
        learner.config.refine_steps = k
        outcome = torch.tensor([float(r.success) for r in evaluate(learner, episodes=episodes)])
        first = outcome if first is None else first
        diff = outcome - first
        half = 1.96 * float(diff.std()) / math.sqrt(episodes) if episodes > 1 else float("nan")
        rows.append(
            {
                "refine_steps": k,
                "success": float(outcome.mean()),
                "delta": float(diff.mean()),
                "half": half,
            }
        )
    return rows


def action_effects(learner: LPBLearner, root: str | None, rows: int, seed: int) -> dict[str, Any]:
    """What the refinement does to the first executed action on ``rows`` D_E rows."""
    expert = load_task_data(learner.task.name, "expert", root)
    generator = torch.Generator().manual_seed(seed)
    index = torch.randperm(len(expert), generator=generator)[:rows]
    batch = learner.batch_tensors(expert, index, "expert")
    obs, a_expert = batch["obs"], batch["action"][:, 0]
    refine = learner.config.refine_steps
    learner.config.refine_steps = 0
    a_dp = learner.plan(obs, torch.Generator().manual_seed(seed))[:, 0]
    learner.config.refine_steps = refine
    a_ref = learner.plan(obs, torch.Generator().manual_seed(seed))[:, 0]
    assert learner.normalizer is not None
    zero = learner.normalizer.action(torch.zeros_like(a_expert))
    state = obs[:, -1]
    dynamics = learner.dynamics
    with torch.no_grad():
        next_true = learner.normalizer.obs(expert.next_obs[index])
        barrier = {
            name: float(dynamics.barrier(dynamics(state, a)).mean())
            for name, a in (("expert", a_expert), ("dp", a_dp), ("refined", a_ref), ("zero", zero))
        }
        model_error = float(((dynamics(state, a_expert) - next_true) ** 2).sum(-1).mean())
        step_size = float(((next_true - state) ** 2).sum(-1).mean())

    def norm(x: torch.Tensor) -> float:
        return float(x.norm(dim=-1).mean())

    return {
        "rows": len(index),
        "moved": norm(a_ref - a_dp),
        "dp_to_expert": norm(a_dp - a_expert),
        "refined_to_expert": norm(a_ref - a_expert),
        "dp_norm": norm(a_dp),
        "refined_norm": norm(a_ref),
        "barrier": barrier,
        "model_error": model_error,
        "step_size": step_size,
    }


def markdown(header: list[str], rows: list[list[str]]) -> str:
    """A markdown table, the first column left-aligned and the others right-aligned."""
    lines = ["| " + " | ".join(header) + " |", "|---" + "|---:" * (len(header) - 1) + "|"]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def _report(args: argparse.Namespace) -> int:
    learner = load(args.model, args.root, args.finish)
    if args.save:
        learner.save(args.save)
    for field in ("refine_lr", "anchor", "refine_optimizer"):
        if getattr(args, field) is not None:
            setattr(learner.config, field, getattr(args, field))
    steps = [int(s) for s in args.refine_steps.split(",")]
    config = learner.config
    print(
        f"{learner.task.name}, update {learner.step}, refine_lr {config.refine_lr}, anchor "
        f"{config.anchor}, {config.refine_optimizer}, {args.episodes} episodes per row\n"
    )
    success = []
    for row in success_by_refinement(learner, steps, args.episodes):
        lo, hi = 100 * (row["delta"] - row["half"]), 100 * (row["delta"] + row["half"])
        interval = f"{100 * row['delta']:+.1f} [{lo:+.1f}, {hi:+.1f}]"
        success.append([str(row["refine_steps"]), f"{100 * row['success']:.1f}", interval])
    print(markdown(["refine_steps", "success", "paired Δ vs first row (95% CI)"], success))
    config.refine_steps = max(steps)
    fx = action_effects(learner, args.root, args.rows, args.seed)
    moves = ["moved", "dp_to_expert", "refined_to_expert", "dp_norm", "refined_norm"]
    print(f"\nFirst executed action on {fx['rows']} D_E rows (normalised units):\n")
    print(
        markdown(
            ["‖a_ref − a_DP‖", "‖a_DP − a_E‖", "‖a_ref − a_E‖", "‖a_DP‖", "‖a_ref‖"],
            [[f"{fx[k]:.3f}" for k in moves]],
        )
    )
    barrier = [f"{fx['barrier'][k]:.4f}" for k in ("expert", "dp", "refined", "zero")]
    print()
    print(
        markdown(
            ["barrier of f(s, ·)", "a_E", "a_DP", "a_ref", "a = 0"],
            [["mean min_i ‖f − s^E_i‖²", *barrier]],
        )
    )
    print(
        f"\ndynamics error on D_E ‖f(s, a_E) − s'‖²: {fx['model_error']:.4f}; "
        f"expert step ‖s' − s‖²: {fx['step_size']:.4f}"
    )
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("model", help="a saved LPB-Offline learner folder or a checkpoint.pt")
    add_root_argument(parser)
    parser.add_argument("--episodes", type=int, default=200, help="episodes per setting")
    parser.add_argument("--refine-steps", default="0,10", help="comma list; the first is the base")
    parser.add_argument("--rows", type=int, default=512, help="D_E rows for the action effects")
    parser.add_argument("--seed", type=int, default=0, help="rows and DP sampling noise")
    parser.add_argument(
        "--finish", action="store_true", help="train a checkpoint to its last update first"
    )
    parser.add_argument("--save", help="also save the (finished) learner to this folder")
    parser.add_argument("--refine-lr", type=float, help="override the model's refine_lr")
    parser.add_argument("--anchor", type=float, help="override the model's anchor weight")
    parser.add_argument(
        "--refine-optimizer", choices=["adam", "sgd"], help="override the model's optimizer"
    )
    parser.set_defaults(func=_report)
    return run_command(parser, parser.parse_args())


if __name__ == "__main__":
    raise SystemExit(main())
