"""Train the Parking expert: stable-baselines3 SAC + HER on lcgym's numpy ``parking-v0``.

The paper's Parking expert is a SAC-trained policy (Appendix, Table "Dataset"). This script
trains one, evaluates it every ``--eval-every`` steps on held-out seeds and exports the actor
of the best evaluation to ``lcgym/tasks/checkpoints/parking_sac.npz`` (weights + the
observation key order + metadata: seed, steps, success rate, command). ``ParkingExpert`` reads
that file with numpy only.

    python scripts/train_parking_expert.py                  # the committed checkpoint
    python scripts/train_parking_expert.py --resume         # continue from runs/parking_expert

SB3 seeds its own global RNGs from ``--seed`` (``set_random_seed``); that is confined to this
offline script. Needs ``pip install 'lcgym[parking]'``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch
from gymnasium.wrappers import TimeLimit

from lcgym.tasks.parking import CHECKPOINT, ParkingExpert, flatten, make_goal_env

EVAL_SEED_OFFSET = 2_000_000_000
"""Evaluation seeds of this script (disjoint from dataset and benchmark seeds)."""


def make_train_env(horizon: int) -> TimeLimit:
    return TimeLimit(make_goal_env(), max_episode_steps=horizon)


def export_actor(model: object, path: Path, metadata: dict) -> None:
    """Write the SAC actor (ReLU MLP + mean head; tanh applied by the reader) to ``path``."""
    actor = model.actor
    linears = [m for m in actor.latent_pi if isinstance(m, torch.nn.Linear)]
    arrays = {f"w{i}": lin.weight.detach().double().numpy() for i, lin in enumerate(linears)}
    arrays |= {f"b{i}": lin.bias.detach().double().numpy() for i, lin in enumerate(linears)}
    arrays["mu_w"] = actor.mu.weight.detach().double().numpy()
    arrays["mu_b"] = actor.mu.bias.detach().double().numpy()
    arrays["n_hidden"] = np.array(len(linears))
    arrays["key_order"] = np.array(list(model.observation_space.spaces))
    write_checkpoint(path, arrays, metadata)


def write_checkpoint(path: Path, arrays: dict[str, np.ndarray], metadata: dict) -> None:
    """Atomically write the actor arrays and JSON metadata to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez_compressed(tmp, **{**arrays, "metadata": np.array(json.dumps(metadata))})
    tmp.replace(path)


def evaluate(expert: ParkingExpert, episodes: int, horizon: int) -> dict[str, float]:
    """Success rate, crash rate and mean length of successes over held-out seeds."""
    env = make_goal_env()
    successes, crashes, lengths = 0, 0, []
    for episode in range(episodes):
        obs, _ = env.reset(seed=EVAL_SEED_OFFSET + episode)
        length = 0
        while length < horizon:
            obs, _, terminated, _, info = env.step(expert.act(flatten(obs)))
            length += 1
            if terminated:
                break
        if info["is_success"]:
            successes += 1
            lengths.append(length)
        crashes += bool(info["crashed"])
    return {
        "success": successes / episodes,
        "crash": crashes / episodes,
        "steps_per_success": float(np.mean(lengths)) if lengths else float("nan"),
        "episodes": episodes,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=80_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--horizon", type=int, default=80, help="training episode limit")
    parser.add_argument("--net", type=int, nargs="+", default=[256, 256])
    parser.add_argument("--eval-every", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=50)
    parser.add_argument("--final-episodes", type=int, default=100)
    parser.add_argument("--work", type=Path, default=Path("runs/parking_expert"))
    parser.add_argument("--out", type=Path, default=CHECKPOINT)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args(argv)

    from lcgym.utils import require

    require("stable_baselines3", "lcgym[parking]")
    from stable_baselines3 import SAC, HerReplayBuffer
    from stable_baselines3.common.callbacks import BaseCallback

    torch.set_num_threads(1)
    args.work.mkdir(parents=True, exist_ok=True)
    env = make_train_env(args.horizon)
    model_path, buffer_path = args.work / "model.zip", args.work / "buffer.pkl"
    best_path, best_json = args.work / "best.npz", args.work / "best.json"
    if args.resume and model_path.exists():
        model = SAC.load(model_path, env=env)
        model.load_replay_buffer(buffer_path)
    else:
        model = SAC(
            "MultiInputPolicy",
            env,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"n_sampled_goal": 4, "goal_selection_strategy": "future"},
            learning_rate=1e-3,
            buffer_size=200_000,
            learning_starts=1_000,
            batch_size=256,
            tau=0.05,
            gamma=0.95,
            policy_kwargs={"net_arch": list(args.net)},
            seed=args.seed,
            verbose=0,
        )
    best = json.loads(best_json.read_text()) if args.resume and best_json.exists() else {}

    command = "python scripts/train_parking_expert.py " + " ".join(argv or sys.argv[1:])

    class EvalAndCheckpoint(BaseCallback):
        """Every ``eval_every`` steps: evaluate, keep the best actor, save model + buffer."""

        def _on_step(self) -> bool:
            if self.num_timesteps % args.eval_every:
                return True
            meta = {
                "algorithm": "SAC + HER (stable-baselines3)",
                "seed": args.seed,
                "timesteps": int(self.num_timesteps),
                "net_arch": list(args.net),
                "command": command.strip(),
            }
            export_actor(self.model, args.work / "current.npz", meta)
            result = evaluate(ParkingExpert(args.work / "current.npz"), args.eval_episodes, 80)
            print(f"step {self.num_timesteps}: {json.dumps(result)}", flush=True)
            if result["success"] >= best.get("success", -1.0):
                best.update(result, timesteps=int(self.num_timesteps))
                export_actor(self.model, best_path, meta)
                best_json.write_text(json.dumps(best))
            self.model.save(model_path)
            self.model.save_replay_buffer(buffer_path)
            return True

    remaining = args.timesteps - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=EvalAndCheckpoint(), reset_num_timesteps=False)
    final = evaluate(ParkingExpert(best_path), args.final_episodes, 80)
    with np.load(best_path) as data:
        arrays = {key: data[key] for key in data.files if key != "metadata"}
        meta = json.loads(str(data["metadata"]))
    meta["evaluation"] = {**final, "seeds": f"{EVAL_SEED_OFFSET} + i", "horizon": 80}
    write_checkpoint(args.out, arrays, meta)
    print(f"wrote {args.out}: {json.dumps(meta['evaluation'])}")


if __name__ == "__main__":
    main()
