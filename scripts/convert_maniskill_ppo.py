"""Convert the PegInsert PPO checkpoint of CHYang25/LLF-Bench (MIT) into a small ``.npz``.

    python scripts/convert_maniskill_ppo.py \\
        LLF-Bench/llfbench/envs/maniskill/oracles/rl_trainer/runs/\\
ppo-PegInsertionSide-v1-state-42-walltime_efficient/ckpt_2151.pt \\
        lcgym/tasks/checkpoints/peginsert_ppo.npz

The checkpoint is a plain ``state_dict`` of ManiSkill's ``ppo_fast`` agent: an actor
``actor_mean`` 43 → 256 → 256 → 256 → 8 (``torch.nn.Linear`` at indices 0, 2, 4, 6 with tanh
between them), a per-dimension ``actor_logstd`` and a critic (not kept). It is read with
``torch.load(weights_only=True)``; the ``.npz`` holds ``w0, b0, …, log_std`` and a JSON
``metadata`` string (source repository, path, commit, licence, the file's SHA-256), so lcgym
runs the expert in numpy.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import pickle
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

SOURCE = "https://github.com/CHYang25/LLF-Bench"
COMMIT = "7ac156249c14bb8f50a7c2caaf5b61832c2d14e4"
PATH = (
    "llfbench/envs/maniskill/oracles/rl_trainer/runs/"
    "ppo-PegInsertionSide-v1-state-42-walltime_efficient/ckpt_2151.pt"
)


def convert(checkpoint: Path, out: Path, source: str, commit: str) -> dict[str, Any]:
    """Write ``out`` from ``checkpoint``; returns the arrays' shapes and the metadata."""
    raw = checkpoint.read_bytes()
    state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    indices = sorted(
        {int(k.split(".")[1]) for k in state if k.startswith("actor_mean.")}
    )  # Linear layers; the tanh activations sit between them
    if not indices:
        raise KeyError("actor_mean")
    arrays: dict[str, np.ndarray] = {}
    for i, index in enumerate(indices):
        arrays[f"w{i}"] = state[f"actor_mean.{index}.weight"].float().numpy()
        arrays[f"b{i}"] = state[f"actor_mean.{index}.bias"].float().numpy()
    arrays["log_std"] = state["actor_logstd"].float().numpy().reshape(-1)
    metadata = {
        "source": source,
        "path": PATH,
        "commit": commit,
        "license": "MIT",
        "sha256": hashlib.sha256(raw).hexdigest(),
        "layer_sizes": [int(state[f"actor_mean.{indices[0]}.weight"].shape[1])]
        + [int(state[f"actor_mean.{i}.weight"].shape[0]) for i in indices],
        "activation": "tanh",
        "control_mode": "pd_joint_delta_pos",
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savez(out, n_layers=len(indices), metadata=json.dumps(metadata), **arrays)
    return {"shapes": {k: v.shape for k, v in arrays.items()}, **metadata}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("checkpoint", type=Path, help="LLF-Bench's ckpt_2151.pt")
    parser.add_argument("out", type=Path, help="the .npz to write")
    parser.add_argument("--source", default=SOURCE)
    parser.add_argument("--commit", default=COMMIT, help="LLF-Bench commit of the checkpoint")
    args = parser.parse_args()
    if not args.checkpoint.is_file():
        parser.error(f"no such checkpoint: {args.checkpoint}")  # one line, exit 2
    try:
        result = convert(args.checkpoint, args.out, args.source, args.commit)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, KeyError, EOFError) as err:
        parser.error(f"{args.checkpoint} is not a ppo_fast state_dict ({type(err).__name__})")
    print(json.dumps(result, default=str))


if __name__ == "__main__":
    main()
