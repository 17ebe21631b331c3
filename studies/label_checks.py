"""Measurements behind the label generator's rules and documented deviations (docs/labels.md).

    python studies/label_checks.py --episodes 100 [--tasks sweep,boxclose]

Episodes reset with the held-out evaluation seeds ``EVAL_SEED_OFFSET + i``. For every
registered task (default) it prints, over the expert's episodes:

* stage regressions: the share of expert episodes in which <T>'s declared progress ever
  decreases, and the share of successful episodes whose last transition is on the final
  stage (n/a for tasks whose stages are unordered, e.g. Maze's compass directions);
* <M> agreement with the expert's next move: the share of the <M> items on expert and on
  random steps that point the way π_E(s_{t+1}) moves (per task family, see ``AGREEMENT``);
* the expert's good-<A> share and a uniform random policy's good-<A> share and share of steps
  with <M> guidance.

For MetaWorld tasks it adds the object height at MetaWorld's raw reset and after 11 no-op
simulator steps (why the env settles the scene at reset), the expert's good-<A> share with
the reference's strict rule vs the 1 cm reach tolerance, and (BoxClose) the share of the
expert's gripped (lift/place) steps on which MuJoCo's pad-contact test is False (why
BoxClose keeps the command-based "gripped").
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import lcgym
from lcgym.core.task import Task, Transition
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.adroit import AdroitTaskEnv
from lcgym.tasks.metaworld import GRAB_THRESHOLD, MetaWorldTaskEnv
from lcgym.tasks.parking import heading
from lcgym.tasks.peginsert import PegInsertTaskEnv, PpoExpert, features


@dataclass
class Step:
    """One labelled transition of a rollout."""

    transition: Transition
    codes: np.ndarray


@dataclass
class Episode:
    steps: list[Step] = field(default_factory=list)
    success: bool = False


def rollouts(task: Task, episodes: int, policy: str, on_step: Callable | None = None) -> list:
    """Episodes of the expert (``policy="expert"``) or of uniform random actions."""
    env = gym.make(task.env_id)
    env.action_space.seed(0)
    result = []
    for i in range(episodes):
        obs, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        episode, done = Episode(), False
        while not done:
            expert = info["expert_action"]
            action = expert if policy == "expert" else env.action_space.sample()
            next_obs, _, terminated, truncated, info = env.step(action)
            executed = np.clip(np.asarray(action, np.float64), task.action_low, task.action_high)
            t = Transition(obs, executed, next_obs, expert, info["expert_action"], info)
            episode.steps.append(Step(t, info["critique_codes"].copy()))
            if on_step is not None:
                on_step(env, info)
            obs, done = next_obs, terminated or truncated
        episode.success = bool(info["success"])
        result.append(episode)
    env.close()
    return result


# ------------------------------------------------ <M> agreement with the expert's next move


def metaworld_agrees(slot: str, value: int, t: Transition) -> bool:
    """Axis: sign of π_E(s_{t+1})'s target − hand; gripper: π_E(s_{t+1})'s grab command."""
    expert = np.asarray(t.next_expert_action, dtype=np.float64)
    if slot == "gripper":
        return expert[3] > GRAB_THRESHOLD if value == 2 else expert[3] < GRAB_THRESHOLD
    axis = "xyz".index(slot)
    residual = expert[axis] - t.next_obs[axis]
    return bool(residual >= 0) == (value == 1)


def maze_agrees(slot: str, value: int, t: Transition) -> bool:
    """Signed angle φ from the velocity at s_{t+1} to π_E(s_{t+1}): ahead, behind, left, right."""
    del value
    v, e = t.next_obs[2:4], np.asarray(t.next_expert_action, dtype=np.float64)
    if np.linalg.norm(v) < 1e-3:
        return slot == "forward"
    phi = math.atan2(v[0] * e[1] - v[1] * e[0], v[0] * e[0] + v[1] * e[1])
    return {
        "forward": abs(phi) < math.pi / 2,
        "slow": abs(phi) > math.pi / 2,
        "left": phi > 0,
        "right": phi < 0,
    }[slot]


def parking_agrees(slot: str, value: int, t: Transition) -> bool:
    """π_E(s_{t+1})'s throttle (vs the direction of motion) and steer signs."""
    del value
    throttle, steer = (float(x) for x in t.next_expert_action)
    velocity = t.next_obs[2:4]
    if np.linalg.norm(velocity) < 1e-3:
        motion = 1.0 if throttle > 0 else -1.0
    else:
        ahead = math.cos(math.atan2(velocity[1], velocity[0]) - heading(t.next_obs[4:6]))
        motion = 1.0 if ahead > 0 else -1.0
    return {
        "forward": throttle > 0,
        "backward": throttle < 0,
        "slow": throttle * motion <= 1e-4,
        "right": steer > 0,
        "left": steer < 0,
    }[slot]


def blockpush_agrees(slot: str, value: int, t: Transition) -> bool:
    """Axis: sign of π_E(s_t)'s target − the effector at s_{t+1} (the oracle's correction)."""
    axis = "xy".index(slot)
    residual = float(t.expert_action[axis]) - float(t.next_obs[6 + axis])
    return bool(residual >= 0) == (value == 1)


AGREEMENT: dict[str, Callable[[str, int, Transition], bool]] = {
    "lcgym.tasks.metaworld": metaworld_agrees,
    "lcgym.tasks.blockpush": blockpush_agrees,
    "lcgym.tasks.maze": maze_agrees,
    "lcgym.tasks.parking": parking_agrees,
}
"""Next-move check per task family (the labeler's module); other families print n/a."""


def agreement(task: Task, episodes: list[Episode]) -> tuple[float, int]:
    """Share of emitted <M> items (head slots) that agree with the expert's next move."""
    check = AGREEMENT.get(type(task.make_labeler()).__module__)
    if check is None:
        return float("nan"), 0
    slots = [s.name for s in task.schema.head_slots]
    agree = []
    for episode in episodes:
        for step in episode.steps:
            for column, slot in enumerate(slots, start=2):
                if step.codes[column] > 0:
                    agree.append(check(slot, int(step.codes[column]), step.transition))
    return (float(np.mean(agree)) if agree else float("nan")), len(agree)


# ------------------------------------------------ stage regressions


def stage_regressions(task: Task, episodes: list[Episode]) -> tuple[float, float] | None:
    """(share of episodes with a progress decrease, share of successes ending on the last stage)."""
    progress = np.array([s.progress for s in task.schema.stages])
    if np.all(progress == progress[0]):
        return None
    regressed, final = [], []
    for episode in episodes:
        values = progress[[int(s.codes[0]) for s in episode.steps]]
        regressed.append(bool(np.any(np.diff(values) < 0)))
        if episode.success:
            final.append(bool(values[-1] == progress.max()))
    return float(np.mean(regressed)), float(np.mean(final)) if final else float("nan")


# ------------------------------------------------ MetaWorld-only checks


def settle_drop(env: MetaWorldTaskEnv) -> tuple[float, float]:
    raw = MetaWorldTaskEnv(env.env_name, settle_substeps=0)
    raw.reset(seed=0)
    before = raw.object_position[2]
    for _ in range(11):
        raw._simulate(np.zeros(3), -1.0)
    return float(before), float(raw.object_position[2])


def metaworld_report(task: Task, env: MetaWorldTaskEnv, episodes: int) -> list[str]:
    contact_off: list[bool] = []

    def contact(env: gym.Env, info: dict) -> None:
        if env.unwrapped.env_name == "box-close-v3" and info["critique_codes"][0] > 0:
            mw = env.unwrapped.mw
            contact_off.append(not mw.touching_object(mw.data.geom("BoxHandleGeom").id))

    expert = rollouts(task, episodes, "expert", on_step=contact)
    reach_tolerance = task.make_labeler().reach_tolerance
    strict, tolerant = [], []
    for episode in expert:
        for step in episode.steps:
            t = step.transition
            target = np.asarray(t.expert_action[:3], dtype=np.float64)
            before = np.linalg.norm(target - t.obs[:3])
            after = np.linalg.norm(target - t.next_obs[:3])
            strict.append(after <= before)
            tolerant.append(after <= before or after < reach_tolerance)
    z0, z11 = settle_drop(env)
    lines = [
        f"object z at raw reset {z0:.3f} -> after 11 no-op steps {z11:.3f}",
        f"expert good <A>: strict rule {100 * np.mean(strict):.1f}%, "
        f"with 1 cm reach tolerance {100 * np.mean(tolerant):.1f}%",
    ]
    if contact_off:
        lines.append(f"expert gripped steps with no pad contact: {100 * np.mean(contact_off):.1f}%")
    return lines


def _adroit_point(name: str, adroit: Any, stage: int) -> np.ndarray:
    """The body a stage's direction phrases move (label-rules §7): Hammer get → palm, lift →
    hammer, swing / hammer → head; Relocate go / grip → palm, carry → ball."""
    data = adroit.data
    if name == "hammer":
        if stage == 1:
            return np.array(data.xpos[adroit.obj_body_id])
        site = adroit.S_grasp_site_id if stage == 0 else adroit.tool_site_id
        return np.array(data.site_xpos[site])
    if stage == 2:
        return np.array(data.xpos[adroit.obj_body_id])
    return np.array(data.site_xpos[adroit.S_grasp_site_id])


def adroit_report(task: Task, episodes: int) -> list[str]:
    """<M> direction items on random steps against the expert's next move, simulated: from
    s_{t+1}, one step of π_E(s_{t+1}) on a copy of the MuJoCo state; an item agrees when the
    stage's body moves that way along that axis."""
    import mujoco

    env = gym.make(task.env_id)
    env.action_space.seed(0)
    adroit = env.unwrapped.adroit
    fields = ("qpos", "qvel", "act", "ctrl", "qacc_warmstart", "time")
    agree = []
    for i in range(episodes):
        _, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        done = False
        while not done:
            _, _, terminated, truncated, info = env.step(env.action_space.sample())
            done = terminated or truncated
            stage, directions = int(info["critique_codes"][0]), info["critique_codes"][2:5]
            if not np.any(directions > 0):
                continue
            saved = {f: np.copy(getattr(adroit.data, f)) for f in fields}
            before = _adroit_point(task.name, adroit, stage)
            adroit.step(np.asarray(info["expert_action"], dtype=np.float64))
            moved = _adroit_point(task.name, adroit, stage) - before
            for f in fields:  # back to s_{t+1}: the random rollout goes on from there
                if f == "time":
                    adroit.data.time = float(saved[f])
                else:
                    getattr(adroit.data, f)[:] = saved[f]
            mujoco.mj_forward(adroit.model, adroit.data)
            agree += [bool(moved[k] > 0) == (v == 1) for k, v in enumerate(directions) if v > 0]
    env.close()
    return [
        f"<M> direction items of random steps agreeing with the expert's simulated next move: "
        f"{pct(float(np.mean(agree)) if agree else float('nan'))} of {len(agree)}"
    ]


LOOKAHEAD = (1, 5)
"""PegInsert: the expert steps simulated after a labelled step (see :func:`peginsert_report`)."""


def peginsert_report(task: Task, episodes: int) -> list[str]:
    """<M> items against the expert's next move, simulated: from s_{t+1}, ``k`` steps of the
    expert's mean action on a copy of ManiSkill's state (k = 1 and k = 5: one 50 ms step is
    dominated by the joints' momentum from a_t); a translation item agrees when the tcp
    (reach, grip) or the peg (later stages) moves the way it names along that axis, a rotation
    item when the peg turns the way it names (ρ_i, the rotation still to make, then moves
    against the item's sign). On uniform random steps (which rarely grip the peg)
    and on a noisy expert's (π_E + N(0, 0.2²), which reaches the rotation stages)."""
    env = gym.make(task.env_id)
    env.action_space.seed(0)
    base = env.unwrapped
    slots = [s.name for s in task.schema.head_slots]
    rng = np.random.default_rng(0)
    mean = PpoExpert(deterministic=True)
    agree = {
        (p, k, kind): []
        for p in ("random", "noisy")
        for k in LOOKAHEAD
        for kind in ("translation", "rotation")
    }
    for policy, i in ((p, i) for p in ("random", "noisy") for i in range(episodes)):
        _, info = env.reset(seed=EVAL_SEED_OFFSET + i)
        done = False
        while not done:
            action = env.action_space.sample()
            if policy == "noisy":
                noise = 0.2 * rng.standard_normal(task.act_dim)
                action = np.clip(info["expert_action"] + noise, -1, 1).astype(np.float32)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            codes = info["critique_codes"]
            if done or not np.any(codes[3:] > 0):
                continue
            point = slice(18, 21) if int(codes[0]) <= 1 else slice(25, 28)
            saved, later = base.scene.get_state_dict(), obs
            for k in range(1, max(LOOKAHEAD) + 1):
                later, *_ = base.step(mean.act(later))
                if k not in LOOKAHEAD:
                    continue
                step = later[point] - obs[point]
                turn = features(later)["rho"] - features(obs)["rho"]
                for column, slot in enumerate(slots, start=2):
                    value = int(codes[column])
                    if value == 0 or slot == "gripper":
                        continue
                    if slot in "xyz":
                        moved = step["xyz".index(slot)]
                        agree[policy, k, "translation"].append(bool(moved > 0) == (value == 1))
                    else:
                        # ρ is the rotation still to make: turning the way an item names shrinks it
                        turned = turn[("roll", "pitch", "yaw").index(slot)]
                        agree[policy, k, "rotation"].append(bool(turned < 0) == (value == 1))
            base.scene.set_state_dict(saved)
            base.obs = obs
    env.close()
    return [
        f"<M> {kind} items of {policy} steps agreeing with the expert's next {k} simulated "
        f"step(s): {pct(float(np.mean(v)) if v else float('nan'))} of {len(v)}"
        for (policy, k, kind), v in agree.items()
    ]


def pct(x: float) -> str:
    return "n/a" if x != x else f"{100 * x:.1f}%"


def report(task: Task, episodes: int, simulated: int | None = None) -> list[str]:
    expert = rollouts(task, episodes, "expert")
    random = rollouts(task, episodes, "random")
    lines = [f"## {task.name} ({episodes} episodes, seeds {EVAL_SEED_OFFSET} + i)"]
    successes = [e.success for e in expert]
    lines.append(f"expert success {pct(float(np.mean(successes)))}")
    regressions = stage_regressions(task, expert)
    if regressions is None:
        lines.append("stage regressions: n/a (unordered stages)")
    else:
        lines.append(
            f"expert episodes with a stage regression {pct(regressions[0])}; successful "
            f"episodes ending on the final stage {pct(regressions[1])}"
        )
    for name, eps in (("expert", expert), ("random", random)):
        share, count = agreement(task, eps)
        lines.append(
            f"<M> items agreeing with the expert's next move ({name}): {pct(share)} of {count}"
        )
    codes = {
        n: np.concatenate([[s.codes for s in e.steps] for e in eps])
        for n, eps in (("expert", expert), ("random", random))
    }
    lines.append(f"expert good <A> {pct(float(np.mean(codes['expert'][:, 1] == 1)))}")
    lines.append(
        f"random policy: good <A> {pct(float(np.mean(codes['random'][:, 1] == 1)))}, steps with "
        f"<M> guidance {pct(float(np.mean(np.any(codes['random'][:, 2:] > 0, axis=1))))}"
    )
    base = task.make_base_env()
    if isinstance(base, MetaWorldTaskEnv):
        lines += metaworld_report(task, base, episodes)
    if isinstance(base, AdroitTaskEnv):
        lines += adroit_report(task, simulated or episodes)
    if isinstance(base, PegInsertTaskEnv):
        lines += peginsert_report(task, simulated or episodes)
    base.close()
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument(
        "--tasks",
        default=",".join(t.name for t in lcgym.list_tasks()),
        help="comma-separated task names (default: every registered task)",
    )
    parser.add_argument(
        "--simulated-episodes",
        type=int,
        help="episodes of the simulated next-move checks (Adroit, PegInsert; default --episodes)",
    )
    args = parser.parse_args()
    for name in args.tasks.split(","):
        lines = report(lcgym.get_task(name), args.episodes, args.simulated_episodes)
        print("\n".join(lines), flush=True)


if __name__ == "__main__":
    main()
