"""Parking: highway-env ``parking-v0`` (label-rules.md §3, the paper's Parking task).

Setting: park the car in the goal spot of a 14 × 2 lot (kinematic bicycle model, walls on,
no parked vehicles). The car starts at the origin with a random heading, the goal is a random
free spot; both are drawn on every reset from the seed. 18-D observation: the three 6-D parts
of highway-env's goal observation ``[x, y, vx, vy, cos_h, sin_h] / [100, 100, 5, 5, 1, 1]`` in
the order observation, achieved goal, desired goal; 2-D action [throttle, steer] in [-1, 1]²
(±5 m/s², ±45°). Horizon 80; the episode terminates on success (highway-env's
``is_success``) or on a crash.

The observation is computed with numpy directly from the vehicle's state instead of
highway-env's pandas ``DataFrame`` path (same values, several times faster;
``numpy_observation=False`` restores the original path, and a test checks the equality).

Expert: an SB3 SAC + HER policy trained by ``scripts/train_parking_expert.py``; its actor is
exported to a small ``.npz`` (``lcgym/tasks/checkpoints/parking_sac.npz``) and evaluated in
numpy, deterministically (the squashed mean action), so neither SB3 nor torch is needed to use
the task.

Labels (§3): <T> align / go to the spot / park from the heading difference to the goal (72°)
and the distance to it (7 m), with hysteresis: an aligned car stays aligned until it is 108°
off the goal heading (aligned with the reversed spot), a parking car stays parking until it is
8 m away; <A> bad iff the throttle or the steer has the opposite sign to
the expert's at s_t; a crash replaces the label with ``A + "the car is crashed, …"``; <M> one
throttle phrase (forward / backward / slow down) and an optional steer phrase (right / left)
from the expert at s_{t+1}. Fixes: headings are read from the true indices (cos at 4, sin at
5; vx, vy at 2, 3), and a (near) stationary car takes its forward/backward phrase from the
sign of the expert throttle instead of atan2(0, 0) = 0.
"""

from __future__ import annotations

import functools
import json
import math
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import Critique, Guidance, LabelSchema, PhraseSlot, Stage
from lcgym.core.task import Task, Transition, TransitionLabeler, register_task
from lcgym.utils import load_checkpoint, require

FEATURES = ("x", "y", "vx", "vy", "cos_h", "sin_h")
GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")
"""Order of the goal observation's parts in the flat 18-D observation."""
CHECKPOINT = Path(__file__).parent / "checkpoints" / "parking_sac.npz"
TRAIN_SCRIPT = "scripts/train_parking_expert.py"
ALIGN_ANGLE = 0.4 * math.pi
REACH_RADIUS = 0.07
ALIGN_RELEASE = math.pi - ALIGN_ANGLE
"""An aligned car stays aligned until it is this far off the goal heading (108°): as far as an
unaligned car must come, but measured from the reversed spot heading."""
REACH_RELEASE = 0.08
"""A car within REACH_RADIUS stays "reached" until it is this far (8 m) from the spot."""
THRESHOLD = 1e-4
MIN_SPEED = 1e-3
"""Scaled speed (5 mm/s) below which the car counts as stationary."""


def _vehicle_features(vehicle: Any) -> np.ndarray:
    """``[x, y, vx, vy, cos_h, sin_h]`` of a vehicle or landmark, unscaled (float64)."""
    position = np.asarray(vehicle.position, dtype=np.float64)
    direction = np.array([math.cos(vehicle.heading), math.sin(vehicle.heading)])
    velocity = vehicle.speed * direction
    return np.concatenate([position[:2], velocity, direction])


@functools.cache
def parking_env_class() -> type:
    """highway-env's ``ParkingEnv`` with an optional numpy goal observation (lazy import)."""
    require("highway_env", "lcgym[parking]")
    from highway_env.envs.common.observation import KinematicsGoalObservation
    from highway_env.envs.parking_env import ParkingEnv

    class NumpyGoalObservation(KinematicsGoalObservation):
        """KinematicsGoal observation computed with numpy (no pandas ``DataFrame``)."""

        def observe(self) -> dict[str, np.ndarray]:
            if tuple(self.features) != FEATURES:
                raise ValueError(f"numpy goal observation supports {FEATURES}, got {self.features}")
            vehicle = self.observer_vehicle
            if not vehicle:
                zeros = np.zeros(len(FEATURES))
                return {key: zeros.copy() for key in GOAL_KEYS}
            state = _vehicle_features(vehicle) / self.scales
            goal = _vehicle_features(vehicle.goal) / self.scales
            return {"observation": state, "achieved_goal": state.copy(), "desired_goal": goal}

    class LcgymParkingEnv(ParkingEnv):
        """``parking-v0``; ``numpy_observation`` swaps both goal observers for numpy ones."""

        def __init__(self, numpy_observation: bool = True, render_mode: str | None = None):
            self.numpy_observation = numpy_observation
            super().__init__(render_mode=render_mode)

        def _numpy_observer(self, config: dict[str, Any]) -> NumpyGoalObservation:
            return NumpyGoalObservation(self, **{k: v for k, v in config.items() if k != "type"})

        def define_spaces(self) -> None:
            super().define_spaces()
            if self.numpy_observation:
                self.observation_type = self._numpy_observer(self.config["observation"])
                self.observation_type_parking = self._numpy_observer(
                    self.PARKING_OBS["observation"]
                )
                self.observation_space = self.observation_type.space()

    return LcgymParkingEnv


def make_goal_env(numpy_observation: bool = True, render_mode: str | None = None) -> gym.Env:
    """The goal-conditioned (dict-observation) parking env, e.g. for SAC + HER training."""
    return parking_env_class()(numpy_observation=numpy_observation, render_mode=render_mode)


def flatten(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Dict goal observation → flat 18-D observation (observation, achieved, desired goal)."""
    return np.concatenate([np.asarray(obs[key], dtype=np.float64) for key in GOAL_KEYS])


class ParkingTaskEnv(gym.Env):
    """``parking-v0`` with the flat 18-D observation; terminates on success or crash.

    Args:
        render_mode: forwarded to highway-env.
        numpy_observation: compute the observation with numpy (default) or highway-env's
            pandas path (identical values).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(self, render_mode: str | None = None, numpy_observation: bool = True) -> None:
        self.goal_env = make_goal_env(numpy_observation, render_mode)
        self.render_mode = render_mode
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(18,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def observation(self) -> np.ndarray:
        """The current flat observation (what ``reset``/``step`` last returned)."""
        return flatten(self.goal_env.observation_type.observe())

    @staticmethod
    def _info(info: dict[str, Any]) -> dict[str, Any]:
        return {"success": bool(info["is_success"]), "crashed": bool(info["crashed"])}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.goal_env.reset(seed=seed, options=options)
        return flatten(obs), self._info(info)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"Parking expects an action of shape (2,), got {action.shape}")
        obs, reward, terminated, _, info = self.goal_env.step(action)
        return flatten(obs), float(reward), bool(terminated), False, self._info(info)

    def render(self) -> Any:
        return self.goal_env.render()

    def close(self) -> None:
        self.goal_env.close()


class ParkingExpert:
    """The SAC actor exported by ``scripts/train_parking_expert.py``, evaluated in numpy.

    ``a = tanh(W_mu · relu(… relu(W_0 · x + b_0) …) + b_mu)`` with ``x`` the goal observation's
    parts concatenated in the order SB3's ``CombinedExtractor`` used (stored in the file).

    Args:
        checkpoint: the ``.npz`` file (default: the committed one).
    """

    def __init__(self, checkpoint: str | Path | None = None) -> None:
        path = Path(checkpoint) if checkpoint is not None else CHECKPOINT
        remedy = f"train it with `python {TRAIN_SCRIPT}` (needs `pip install 'lcgym[parking]'`)"
        data = load_checkpoint(path, "Parking expert", remedy)
        self.layers = [(data[f"w{i}"], data[f"b{i}"]) for i in range(int(data["n_hidden"]))]
        self.mu = (data["mu_w"], data["mu_b"])
        self.key_order = [str(k) for k in data["key_order"]]
        self.metadata = json.loads(str(data["metadata"]))
        self.columns = np.concatenate(
            [np.arange(6) + 6 * GOAL_KEYS.index(key) for key in self.key_order]
        )

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for flat observations ``(..., 18)`` → ``(..., 2)`` float32."""
        hidden = np.asarray(obs, dtype=np.float64)[..., self.columns]
        for weight, bias in self.layers:
            hidden = np.maximum(hidden @ weight.T + bias, 0.0)
        return np.tanh(hidden @ self.mu[0].T + self.mu[1]).astype(np.float32)

    def __call__(self, env: gym.Env) -> np.ndarray:
        return self.act(env.observation())


def heading(cos_sin: np.ndarray) -> float:
    """Angle of a (cos, sin) pair."""
    return math.atan2(float(cos_sin[1]), float(cos_sin[0]))


def angle_difference(a: float, b: float) -> float:
    """Wrapped absolute difference of two angles, in [0, π]."""
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


PARKING_SCHEMA = LabelSchema(
    task="parking",
    stages=(
        Stage(
            "align",
            (
                "You should first align your car to the parking spot.",
                "You should first line up your car with the parking spot.",
            ),
            progress=0.0,
        ),
        Stage(
            "approach",
            tuple(f"You should now {v} to the parking spot." for v in ("move", "go", "head")),
            progress=0.5,
        ),
        Stage(
            "park",
            tuple(
                f"You should now {adverb} park your car into the spot."
                for adverb in ("carefully", "slowly", "gently")
            ),
            progress=1.0,
        ),
    ),
    slots=(
        PhraseSlot(
            "forward",
            ("forward",),
            (("go forward.", "go ahead.", "move forward.", "move ahead.", "keep going forward."),),
        ),
        PhraseSlot(
            "backward",
            ("backward",),
            (
                (
                    "go backward.",
                    "go in reverse.",
                    "move backward.",
                    "move in reverse.",
                    "keep going backward.",
                ),
            ),
        ),
        PhraseSlot(
            "slow",
            ("slow down",),
            (("slow down a bit.", "slow down a little.", "brake a bit.", "hit the brakes a bit."),),
        ),
        PhraseSlot(
            "right",
            ("steer right",),
            (
                (
                    "steer a bit right.",
                    "adjust a bit to the right.",
                    "go a bit right.",
                    "turn slightly right.",
                ),
            ),
        ),
        PhraseSlot(
            "left",
            ("steer left",),
            (
                (
                    "steer a bit left.",
                    "adjust a bit to the left.",
                    "go a bit left.",
                    "turn slightly left.",
                ),
            ),
        ),
        PhraseSlot("crash", ("crashed",), (("the car is crashed, you should be more careful.",),)),
    ),
    good_action=tuple(
        f"the action is {w} for the state."
        for w in ("helpful", "good", "right", "useful", "working")
    ),
    bad_action=tuple(
        f"the action is not {w} for the state."
        for w in ("helpful", "good", "right", "useful", "working")
    ),
    override_slots=("crash",),
)


def parking_stage(obs: np.ndarray, previous: int | None = None) -> int:
    """0 not aligned (≥ 72° from the goal heading), 1 aligned, 2 aligned within 7 m.

    ``previous``: the stage of the state before (None: no history). Hysteresis: after stage
    1 or 2 the car counts as aligned up to ALIGN_RELEASE (108°), after stage 2 as reached up
    to REACH_RELEASE (8 m), so the expert's turn-in, which swings the heading past 72°, and a
    car hovering at the 7 m radius do not flip the stage back and forth.
    """
    align_bound = ALIGN_RELEASE if previous in (1, 2) else ALIGN_ANGLE
    reach_bound = REACH_RELEASE if previous == 2 else REACH_RADIUS
    aligned = angle_difference(heading(obs[16:18]), heading(obs[4:6])) < align_bound
    reached = float(np.linalg.norm(obs[12:14] - obs[0:2])) < reach_bound
    return 0 if not aligned else (2 if reached else 1)


def same_signs(action: np.ndarray, expert: np.ndarray) -> bool:
    """<A>: bad iff throttle or steer has the opposite sign to the expert's (0 is never bad)."""
    return not bool(np.any(np.asarray(action) * np.asarray(expert) < 0))


def drive_phrases(obs: np.ndarray, expert: np.ndarray) -> list[Guidance]:
    """<M>: one throttle phrase and an optional steer phrase at ``obs`` = s_{t+1} (§3)."""
    throttle, steer = float(expert[0]), float(expert[1])
    velocity = obs[2:4]
    if float(np.linalg.norm(velocity)) < MIN_SPEED:  # stationary: follow the throttle sign
        moving_forward = throttle > 0
    else:
        psi = math.atan2(float(velocity[1]), float(velocity[0]))
        moving_forward = angle_difference(psi, heading(obs[4:6])) < math.pi / 2
    if moving_forward and throttle > THRESHOLD:
        items = [Guidance("forward", 1)]
    elif not moving_forward and throttle < -THRESHOLD:
        items = [Guidance("backward", 1)]
    else:
        items = [Guidance("slow", 1)]
    if steer > THRESHOLD:
        items.append(Guidance("right", 1))
    elif steer < -THRESHOLD:
        items.append(Guidance("left", 1))
    return items


class ParkingLabeler(TransitionLabeler):
    """<T> align / approach / park, <A> sign rule, crash override, <M> throttle + steer (§3).

    <T> from s_{t+1} and the stage before (hysteresis, :func:`parking_stage`), <A> against
    π_E(s_t), <M> from π_E(s_{t+1}); a crash replaces the label.
    """

    schema = PARKING_SCHEMA

    def __init__(self) -> None:
        self.previous: int | None = None

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        del info
        self.previous = parking_stage(np.asarray(obs))

    def stage(self, t: Transition) -> int:
        return parking_stage(np.asarray(t.next_obs), self.previous)

    def optimal(self, t: Transition) -> bool:
        return same_signs(t.action, t.expert_action)

    def guidance(self, t: Transition) -> list[Guidance]:
        return drive_phrases(np.asarray(t.next_obs), np.asarray(t.next_expert_action))

    def label(self, t: Transition) -> Critique:
        if t.info.get("crashed", False):
            critique = self.schema.critique(self.stage(t), False, [Guidance("crash", 1)])
        else:
            critique = super().label(t)
        self.previous = critique.stage
        return critique


PARKING = register_task(
    Task(
        name="parking",
        title="Parking",
        description=(
            "highway-env parking-v0: park the car in the goal spot (kinematic bicycle model). "
            "18-D observation (observation, achieved goal, desired goal: scaled x, y, vx, vy, "
            "cos h, sin h), 2-D action (throttle, steer), horizon 80, terminates on success "
            "or crash."
        ),
        make_base_env=ParkingTaskEnv,
        make_expert=ParkingExpert,
        make_labeler=ParkingLabeler,
        schema=PARKING_SCHEMA,
        horizon=80,
        observation_names=tuple(
            f"{prefix}{name}" for prefix in ("", "achieved_", "goal_") for name in FEATURES
        ),
        action_names=("throttle", "steer"),
        action_low=(-1.0, -1.0),
        action_high=(1.0, 1.0),
        expert_success_threshold=0.8,
        requirements=("highway-env>=1.10",),
        dataset_version=1,  # v1: <T> hysteresis (v0: the stage of s_{t+1} alone)
    )
)
