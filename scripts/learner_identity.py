"""Tiny-config fingerprint of every registered learner: weights, log rows and predictions.

A refactor that must move no number writes a reference before it and compares after it::

    python scripts/learner_identity.py --write ref.pt     # on the old code
    python scripts/learner_identity.py --check ref.pt     # on the new code: exit 1 on a change

Each case fits a learner's registered tiny config on the tiny BoxClose recipe, the same seed,
and records its modules' and critic's weights (compared with ``torch.equal``), its log rows
without wall time, and its predictions on 16 observations. Besides the plain tiny configs the
cases exercise a learning-rate schedule with warm-up, evaluation during the run, a critic with
held-out episodes, a cosine schedule and early stopping, and a run resumed from its checkpoint.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path
from typing import Any

import torch

from lcgym.data import build, tiny_recipe
from lcgym_algos import available_learners, learner_spec, load_task_data, make_learner

STEPS = 24
"""Policy updates per case (every tiny critic trains fully first)."""

EXTRA_CASES: dict[str, tuple[str, dict[str, Any]]] = {
    "bc+cosine": ("bc", {"lr_schedule": "cosine", "warmup_steps": 5, "eval_every": 8}),
    "lc-bc-reward+early-stop": (
        "lc-bc-reward",
        {
            "critic.holdout": 0.25,
            "critic.eval_every": 5,
            "critic.patience": 2,
            "critic.schedule": "cosine",
            "critic.warmup_steps": 3,
        },
    ),
    "lc-bc+holdout": ("lc-bc", {"critic.holdout": 0.25, "critic.eval_every": 2}),
    "td3+bc+cosine": ("td3+bc", {"lr_schedule": "cosine", "warmup_steps": 4}),
    "edp+cosine": ("edp", {"lr_schedule": "cosine", "warmup_steps": 4, "eval_every": 6}),
    "lc-dp+cosine": ("lc-dp", {"lr_schedule": "cosine", "warmup_steps": 4}),
}


def cases() -> dict[str, tuple[str, dict[str, Any]]]:
    """Every registered learner at its tiny config, plus :data:`EXTRA_CASES`."""
    return {name: (name, {}) for name in available_learners()} | EXTRA_CASES


def fingerprint(
    name: str, extra: dict[str, Any], expert: Any, general: Any, resume_dir: Path | None
) -> dict[str, Any]:
    """Fit one case (through a checkpoint at half the run when ``resume_dir``); its state."""
    overrides = {**learner_spec(name).tiny, **extra}

    def evaluator(learner: Any) -> dict[str, float]:
        return {"probe": float(learner.predict(expert.obs[:1].numpy()).sum())}

    def make() -> Any:
        settings = {"steps": STEPS, "log_every": 4, "checkpoint_every": 6}
        return make_learner(name, task="boxclose", device="cpu", **settings, **overrides)

    learner = make()
    if resume_dir is not None:
        make().fit(
            expert,
            general,
            steps=STEPS // 2,
            checkpoint_dir=resume_dir,
            progress=False,
            evaluator=evaluator,
        )
        learner.fit(expert, general, checkpoint_dir=resume_dir, progress=False, evaluator=evaluator)
    else:
        learner.fit(expert, general, progress=False, evaluator=evaluator)
    weights = {
        f"{key}.{param}": value.detach().clone()
        for key, module in learner.modules().items()
        for param, value in module.state_dict().items()
    }
    if learner.critic is not None:
        weights |= {f"critic.{k}": v.clone() for k, v in learner.critic.state_dict().items()}
    rows = [{k: v for k, v in row.items() if k != "time"} for row in learner.history]
    if resume_dir is not None:  # the resumed log also holds the row of the interruption
        rows = list({row["step"]: row for row in rows}.values())
    obs = expert.obs[:16].numpy()
    return {"weights": weights, "history": rows, "predictions": learner.predict(obs)}


def run(names: list[str] | None) -> dict[str, Any]:
    torch.set_num_threads(1)
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "minari"
        build(tiny_recipe("boxclose"), root=root, progress=False)
        expert = load_task_data("boxclose", "expert", root)
        general = load_task_data("boxclose", "general", root)
        for case, (name, extra) in cases().items():
            if names and case not in names:
                continue
            out[case] = fingerprint(name, extra, expert, general, None)
            resumed = fingerprint(name, extra, expert, general, Path(tmp) / case)
            out[f"{case}@resumed"] = resumed
            print(f"{case}: {len(out[case]['weights'])} tensors", flush=True)
    return out


def differences(reference: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """What differs between two fingerprints (empty: identical)."""
    found = []
    for case, ref in reference.items():
        if case not in current:
            continue
        now = current[case]
        if sorted(ref["weights"]) != sorted(now["weights"]):
            found.append(f"{case}: weight names differ")
        else:
            found += [
                f"{case}: {key} differs"
                for key, value in ref["weights"].items()
                if not torch.equal(value, now["weights"][key])
            ]
        if ref["history"] != now["history"]:
            found.append(f"{case}: log rows differ")
        if not (ref["predictions"] == now["predictions"]).all():
            found.append(f"{case}: predictions differ")
    return found


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", type=Path, help="write the fingerprint here")
    group.add_argument("--check", type=Path, help="compare with the fingerprint written here")
    parser.add_argument("--cases", help="comma-separated case names (default: all)")
    args = parser.parse_args()
    names = args.cases.split(",") if args.cases else None
    current = run(names)
    if args.write:
        torch.save(current, args.write)
        print(f"wrote {len(current)} fingerprints to {args.write}")
        return 0
    found = differences(torch.load(args.check, weights_only=False), current)
    for line in found:
        print(line)
    verdict = f"{len(found)} differences" if found else "identical"
    print(f"{len(current)} cases compared: {verdict}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
