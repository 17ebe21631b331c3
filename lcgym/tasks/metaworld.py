"""MetaWorld Sweep and BoxClose (label-rules.md §4, the paper's "Environment and tasks details").

Setting (the paper's): 9-D observation ``[hand xyz, object xyz, goal xyz]``; 4-D action =
absolute target hand position + grab effort, executed by a P-controller for up to 20
simulator steps (gain 25, early stop once the largest error is below 1e-4); horizon 30; the
episode terminates on success. Object and goal positions are drawn on every reset from the
env's seed.

Deliberate deviations from the reference generator, each measured or argued in
``docs/labels.md``:

* **Settled reset.** MetaWorld drops the lid/cube from above the table at reset; the env
  lets the scene settle (20 simulator steps, hand held, gripper open) before the first
  observation, so the reset observation and the lid position captured there are real.
* **Axis inclusion by distance.** An axis is mentioned when the step *increased* the
  distance to the expert target on that axis (the reference mentions an axis whenever the
  hand's coordinate decreased), with a 1 mm dead-band against simulator jitter.
* **Lid captured at reset.** BoxClose's "lid has moved" test compares with the lid position
  of the current episode's (settled) reset, not of the wrapper's first-ever step.
* **Sweep grab height.** MetaWorld's scripted sweep policy was written for per-step deltas;
  executed as absolute targets it starts sweeping before the gripper has closed on the cube
  (66/100 successes, ``python studies/expert_success.py --variant scripted --tasks sweep``).
  The expert closes the gripper already during the last descent: the script's grab-height
  threshold 0.15 becomes 0.18 (0.17–0.19 all give 100/100; 0.2 closes the gripper at the
  initial pose when the cube starts under the hand). Everything else is the scripted policy.
"""

from __future__ import annotations

from functools import partial
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import (
    AxisSlot,
    ConnectiveRule,
    Guidance,
    LabelSchema,
    PhraseSlot,
    Stage,
)
from lcgym.core.task import (
    ActionOracle,
    LabelRule,
    Task,
    Transition,
    TransitionLabeler,
    register_task,
)
from lcgym.utils import require

GRAB_THRESHOLD = 0.5
"""Grab effort above which the gripper counts as commanded closed (label-rules §4)."""
LIFTED_HEIGHT = 0.06
"""BoxClose: lid height above which the lid counts as lifted (label-rules §4b)."""


def _mw_modules() -> tuple[Any, Any, Any]:
    require("metaworld", "metaworld==3.1.1")
    import metaworld.policies as policies
    import mujoco
    from metaworld.env_dict import ALL_V3_ENVIRONMENTS

    return ALL_V3_ENVIRONMENTS, policies, mujoco


class MetaWorldTaskEnv(gym.Env):
    """A MetaWorld v3 task with the paper's compact observation and absolute-target actions.

    Args:
        env_name: MetaWorld v3 task name, e.g. ``"box-close-v3"``.
        gain: P-controller gain (delta = clip(gain · (target − hand), −1, 1)).
        max_substeps: simulator steps per action at most.
        tolerance: early stop once max |target − hand| is below it.
        settle_substeps: simulator steps of settling after the MetaWorld reset.
        render_mode: forwarded to MetaWorld (``"rgb_array"`` needs an OpenGL backend).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 5}

    def __init__(
        self,
        env_name: str,
        gain: float = 25.0,
        max_substeps: int = 20,
        tolerance: float = 1e-4,
        settle_substeps: int = 20,
        render_mode: str | None = None,
    ) -> None:
        envs, _, self._mujoco = _mw_modules()
        if env_name not in envs:
            raise ValueError(f"unknown MetaWorld v3 task {env_name!r}")
        self.env_name = env_name
        self.gain, self.max_substeps, self.tolerance = gain, max_substeps, tolerance
        self.settle_substeps = settle_substeps
        self.render_mode = render_mode
        mw = envs[env_name](render_mode=render_mode)
        # Goal-observable, re-randomised on every reset from mw.np_random (seeded in reset).
        mw._partially_observable = False
        mw.__dict__.pop("sawyer_observation_space", None)
        mw._freeze_rand_vec = False
        mw.seeded_rand_vec = True
        mw._set_task_called = True
        mw.max_path_length = np.iinfo(np.int32).max
        self.mw = mw
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(9,), dtype=np.float64)
        self.action_space = spaces.Box(
            low=np.append(mw.hand_low, -1.0).astype(np.float32),
            high=np.append(mw.hand_high, 1.0).astype(np.float32),
            dtype=np.float32,
        )

    @property
    def hand(self) -> np.ndarray:
        return np.array(self.mw.get_endeff_pos(), dtype=np.float64)

    @property
    def object_position(self) -> np.ndarray:
        return np.array(self.mw._get_pos_objects()[:3], dtype=np.float64)

    @property
    def goal(self) -> np.ndarray:
        return np.array(self.mw._target_pos, dtype=np.float64)

    def _observation(self) -> np.ndarray:
        return np.concatenate([self.hand, self.object_position, self.goal])

    def _simulate(self, delta: np.ndarray, grab: float) -> None:
        self.mw.set_xyz_action(delta)
        self.mw.do_simulation([grab, -grab], n_frames=self.mw.frame_skip)
        self._mujoco.mj_forward(self.mw.model, self.mw.data)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self.mw.seed(int(seed))
        self.mw.reset()
        for _ in range(self.settle_substeps):
            self._simulate(np.zeros(3), -1.0)
        return self._observation(), {"success": False}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (4,):
            raise ValueError(f"{self.env_name} expects an action of shape (4,), got {action.shape}")
        low, high = self.action_space.low, self.action_space.high
        target = np.clip(action[:3], low[:3], high[:3])
        grab = float(np.clip(action[3], -1.0, 1.0))
        delta = np.zeros(3)
        for _ in range(self.max_substeps):
            error = target - self.hand
            if np.max(np.abs(error)) < self.tolerance:
                break
            delta = np.clip(self.gain * error, -1.0, 1.0)
            self._simulate(delta, grab)
        _, mw_info = self.mw.evaluate_state(self.mw._get_obs(), np.append(delta, grab))
        success = bool(mw_info["success"])
        return self._observation(), float(success), success, False, {"success": success}

    def render(self) -> Any:
        return self.mw.render()

    def close(self) -> None:
        self.mw.close()


# ---------------------------------------------------------------- experts


def _in_bounds(target: np.ndarray, grab: float) -> np.ndarray:
    """The expert's action clipped into the action box, i.e. the action the env executes.

    MetaWorld's scripted targets can lie below the hand's z floor (0.05); the env clips
    them, so ``info["expert_action"]``, D_E's actions and the labels all use the clipped one.
    """
    action = np.append(target, grab)
    return np.clip(action, _ACTION_LOW, _ACTION_HIGH).astype(np.float32)


def _policy_view(env: MetaWorldTaskEnv) -> dict[str, np.ndarray]:
    obs = env._observation()
    return {"hand_pos": obs[0:3], "obj_pos": obs[3:6], "goal_pos": obs[6:9]}


class SweepExpert:
    """MetaWorld's ``SawyerSweepV3Policy`` waypoint + grab, closing the gripper on the way down,
    clipped into the action box.

    The waypoints are the scripted policy's ``_desired_pos``. The grab effort follows its
    ``_grab_effort`` rule (0.7 when the hand is over the cube, the cube is left of x = 0.4 and
    the hand is within ``grab_height`` of the cube's height, else −1) with ``grab_height``
    raised from the script's 0.15 to 0.18, so the fingers close during the last descent step.
    The expert stays a function of the 9-D observation. ``grab_height=0.15`` is the unmodified
    script.
    """

    def __init__(self, grab_height: float = 0.18) -> None:
        self.policy = _mw_modules()[1].SawyerSweepV3Policy
        self.grab_height = grab_height

    def __call__(self, env: gym.Env) -> np.ndarray:
        view = _policy_view(env)
        hand, cube = view["hand_pos"], view["obj_pos"]
        o_d = {"hand_pos": hand, "cube_pos": cube, "goal_pos": view["goal_pos"]}
        target = np.asarray(self.policy._desired_pos(o_d), dtype=np.float64)
        over_cube = np.linalg.norm(hand[:2] - cube[:2]) <= 0.04
        near = over_cube and abs(hand[2] - cube[2]) <= self.grab_height
        grab = 0.7 if near and cube[0] < 0.4 else -1.0
        return _in_bounds(target, grab)


class BoxCloseExpert:
    """MetaWorld's ``SawyerBoxCloseV3Policy`` waypoint + grab, clipped into the action box."""

    def __init__(self) -> None:
        self.policy = _mw_modules()[1].SawyerBoxCloseV3Policy

    def __call__(self, env: gym.Env) -> np.ndarray:
        view = _policy_view(env)
        o_d = {
            "hand_pos": view["hand_pos"],
            "lid_pos": view["obj_pos"],
            "box_pos": view["goal_pos"][:2],
        }
        target = np.asarray(self.policy._desired_pos(o_d), dtype=np.float64)
        return _in_bounds(target, float(self.policy._grab_effort(o_d)))


# ---------------------------------------------------------------- labels


def _gripper_pool(verb: str, participle: str) -> tuple[str, ...]:
    return (
        f"You should {verb} the gripper.",
        f"You need to {verb} the gripper.",
        f"{verb.capitalize()} the gripper.",
        f"The gripper should be {participle}.",
        f"You must {verb} the gripper.",
        f"Please {verb} the gripper.",
    )


GRIPPER = PhraseSlot(
    "gripper",
    ("open", "close"),
    (_gripper_pool("open", "opened"), _gripper_pool("close", "closed")),
)
AXES = (
    AxisSlot("x", ("to the left", "toward the left"), ("to the right", "toward the right")),
    AxisSlot("y", ("to the front", "toward the front"), ("to the back", "toward the back")),
    AxisSlot("z", ("upward", "to the top"), ("downward", "to the bottom")),
)
MW_CONNECTIVES = ConnectiveRule(
    a_good="positive", a_bad="negative", m_good_first="negative", m_good_rest="positive"
)


def _should_need(*phrases: str) -> tuple[str, ...]:
    return tuple(f"You {modal} {p}." for modal in ("should", "need to") for p in phrases)


SWEEP_SCHEMA = LabelSchema(
    task="sweep",
    stages=(
        Stage(
            "reach",
            tuple(
                f"You should {p} the cube."
                for p in ("move to", "fetch", "get to", "move toward", "go to")
            ),
            progress=0.0,
        ),
        Stage(
            "sweep",
            (
                "You should move sideways to the goal.",
                "You should push sideways to the goal.",
                "You should go sideways to the goal.",
                "You should get sideways to the goal.",
                "You should move sideways toward the goal.",
            ),
            progress=1.0,
        ),
    ),
    slots=(GRIPPER, *AXES),
    connectives=MW_CONNECTIVES,
)

BOXCLOSE_SCHEMA = LabelSchema(
    task="boxclose",
    stages=(
        Stage(
            "fetch",
            (*_should_need("fetch the lid", "get the lid"), "You should go to the lid."),
            progress=0.0,
        ),
        Stage("lift", _should_need("lift up the lid", "pick up the lid", "raise the lid"), 0.5),
        Stage(
            "place",
            _should_need(
                "place the lid on the box", "put the lid on the box", "close the lid on the box"
            ),
            1.0,
        ),
    ),
    slots=(GRIPPER, *AXES),
    connectives=MW_CONNECTIVES,
)


REACH_TOLERANCE = 0.01
"""<A>: a hand within this distance of the expert target is never judged bad (m)."""

STRICT_TARGET_RATIO = 0.5
"""Strict <A>: the commanded target must lie within this share of the hand's distance to
the expert target (docs/labels.md, "strict rule")."""

STRICT_TOLERANCE = 0.02
"""Strict <A>: the floor of that radius and the reach tolerance (m)."""


class MetaWorldLabeler(TransitionLabeler):
    """<A>, gripper clause and axis guidance shared by Sweep and BoxClose (label-rules §4).

    * <A> bad iff ‖e − p₁‖ > ‖e − p₀‖ and ‖e − p₁‖ ≥ ``reach_tolerance``, with e the expert
      target at s_t (the reference has no tolerance; see docs/labels.md, deviation 4).
    * <M> is derived from e' = π_E(s_{t+1}), the expert's next move (as for Maze and
      Parking; the reference used e, so its phrases could point away from the next target):
      gripper: e'_grab > 0.5 and a_grab < 0.5 → close; e'_grab < 0.5 and a_grab > 0.5 → open;
      axis i: mentioned iff |e'_i − p₁ᵢ| > |e'_i − p₀ᵢ| and |e'_i − p₁ᵢ| ≥ ``axis_dead_band``;
      direction from the sign of r = e' − p₁, degree from |r_i|.
    Subclasses decide the stage <T> (from s_{t+1}, label-rules §1.1).

    ``strict=True`` is lcgym's stricter <A> (a departure, the ``"strict"`` label rule): the
    progress test above with the tolerance :data:`STRICT_TOLERANCE`, *and* the commanded
    target within max(:data:`STRICT_TARGET_RATIO` · ‖e − p₀‖, :data:`STRICT_TOLERANCE`) of
    e, *and* the grab command on the expert's side of 0.5 (not judged when the expert sends
    exactly 0.5). The paper's rule rewards any step toward e, so uniform random targets are
    good about half the time, as often as noisy-expert ones (docs/labels.md).
    """

    def __init__(
        self,
        axis_dead_band: float = 1e-3,
        reach_tolerance: float = REACH_TOLERANCE,
        strict: bool = False,
    ) -> None:
        self.axis_dead_band = axis_dead_band
        self.reach_tolerance = STRICT_TOLERANCE if strict else reach_tolerance
        self.strict = strict
        self.object_at_reset = np.zeros(3)

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.object_at_reset = np.array(obs[3:6], dtype=np.float64)

    def optimal(self, t: Transition) -> bool:
        target = np.asarray(t.expert_action[:3], dtype=np.float64)
        before = np.linalg.norm(target - t.obs[:3])
        after = np.linalg.norm(target - t.next_obs[:3])
        progress = bool(after <= before or after < self.reach_tolerance)
        if not self.strict:
            return progress
        radius = max(STRICT_TARGET_RATIO * before, STRICT_TOLERANCE)
        on_target = np.linalg.norm(t.action[:3] - target) <= radius
        expert_grab, grab = float(t.expert_action[3]), float(t.action[3])
        same_grab = expert_grab == GRAB_THRESHOLD or (
            (grab > GRAB_THRESHOLD) == (expert_grab > GRAB_THRESHOLD)
        )
        return bool(progress and on_target and same_grab)

    def guidance(self, t: Transition) -> list[Guidance]:
        expert = np.asarray(t.next_expert_action, dtype=np.float64)
        items: list[Guidance] = []
        expert_grab, grab = float(expert[3]), float(t.action[3])
        if expert_grab > GRAB_THRESHOLD and grab < GRAB_THRESHOLD:
            items.append(Guidance("gripper", 2))
        elif expert_grab < GRAB_THRESHOLD and grab > GRAB_THRESHOLD:
            items.append(Guidance("gripper", 1))
        target, before, after = expert[:3], t.obs[:3], t.next_obs[:3]
        for i, slot in enumerate(AXES):
            residual = float(target[i] - after[i])
            grew = abs(residual) > abs(target[i] - before[i])
            if grew and abs(residual) >= self.axis_dead_band:
                items.append(Guidance(slot.name, 1 if residual >= 0 else 2, abs(residual)))
        return items


class SweepLabeler(MetaWorldLabeler):
    """Sweep <T> (§4a): "sweep" iff the cube moved this step (beyond ``moved_tolerance``) and
    either is gripped (within 0.1 of the hand with a grab command above 0.5, the reference's
    test) or has already been swept away from its reset position (beyond ``swept_distance``).

    The second clause keeps the stage at "sweep" when the expert releases the cube past
    x = 0.4 and it slides on to the goal (the reference fell back to "move to the cube").
    """

    schema = SWEEP_SCHEMA

    def __init__(
        self, moved_tolerance: float = 1e-4, swept_distance: float = 0.1, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        self.moved_tolerance = moved_tolerance
        self.swept_distance = swept_distance

    def stage(self, t: Transition) -> int:
        cube, hand = t.next_obs[3:6], t.next_obs[0:3]
        moved = np.linalg.norm(cube - t.obs[3:6]) > self.moved_tolerance
        gripped = np.linalg.norm(cube - hand) < 0.1 and t.action[3] > GRAB_THRESHOLD
        swept = np.linalg.norm(cube - self.object_at_reset) > self.swept_distance
        return int(bool(moved and (gripped or swept)))


class BoxCloseLabeler(MetaWorldLabeler):
    """BoxClose <T> (§4b): gripped = lid within 0.15 of the hand, moved since this episode's
    reset (beyond ``moved_tolerance``) and the gripper commanded closed: grab > 0.5, or
    grab ≥ 0.5 once the lid is lifted (z > 0.06); "place" if gripped and lifted, "lift" if
    gripped, else "fetch".

    MetaWorld's box-close policy sends exactly 0.5 both on its way to the lid and while it
    holds the lid more than 1 cm off-centre in xy; the reference's "> 0.5" dropped the held
    lid from "place" back to "fetch" in the air. A lid above 0.06 is held, so 0.5 counts
    there; on the table a 0.5 command that knocks the lid is still not a grip.

    "Gripped" stays judged from the grab command (the reference's rule): MuJoCo's pad-contact
    test flickers off during a held lift (measured on expert episodes), so a contact rule
    would make the stage flicker.
    """

    schema = BOXCLOSE_SCHEMA

    def __init__(self, moved_tolerance: float = 1e-3, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.moved_tolerance = moved_tolerance

    def stage(self, t: Transition) -> int:
        lid, hand = t.next_obs[3:6], t.next_obs[0:3]
        moved = np.linalg.norm(lid - self.object_at_reset) > self.moved_tolerance
        lifted = lid[2] > LIFTED_HEIGHT
        grab = float(t.action[3])
        closed = grab > GRAB_THRESHOLD or (lifted and grab >= GRAB_THRESHOLD)
        if not (np.linalg.norm(lid - hand) < 0.15 and moved and closed):
            return 0
        return 2 if lifted else 1


# ---------------------------------------------------------------- tasks


def target_minus_hand(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Critic features (..., 3): the commanded hand target − the hand position.

    The P-controller drives the hand toward the target, so this is (up to clipping and the
    20-substep limit) the step's hand displacement, which the <A> rule compares with the
    expert's. Slicing and arithmetic only: NumPy arrays or torch tensors (differentiable).
    """
    return action[..., :3] - obs[..., :3]


def commanded_target_worse(obs: Any, expert_action: Any, action: Any) -> Any:
    """The <A> rule with the hand's next position taken as the commanded target (the
    P-controller's set point), torch tensors (N, ·): bad iff ‖e − a_xyz‖ > ‖e − p₀‖ and
    ‖e − a_xyz‖ ≥ :data:`REACH_TOLERANCE`, e = a^E_xyz, p₀ the hand."""
    target = expert_action[:, :3]
    after = (target - action[:, :3]).norm(dim=1)
    return (after > (target - obs[:, :3]).norm(dim=1)) & (after >= REACH_TOLERANCE)


KINEMATIC_ORACLE = ActionOracle("kinematic <A>", commanded_target_worse)
"""The critic report's ground truth of a perturbed action on Sweep and BoxClose."""

_REQUIREMENTS = ("metaworld==3.1.1", "mujoco==3.3.0")
_STRICT_DEPARTURE = (
    "<A> also needs the commanded target within max(0.5 x the distance to go, 2 cm) of the "
    "expert's and the grab on the expert's side of 0.5 (the paper's rule rewards any step "
    "toward the expert target, random ones included)"
)
_ACTIONS = ("target_x", "target_y", "target_z", "grab_effort")
_ACTION_LOW = (-0.5, 0.4, 0.05, -1.0)
"""MetaWorld's ``hand_low`` (Sawyer tasks) and the grab effort's lower bound."""
_ACTION_HIGH = (0.5, 1.0, 0.5, 1.0)
"""MetaWorld's ``hand_high`` and the grab effort's upper bound."""

SWEEP = register_task(
    Task(
        name="sweep",
        title="Sweep",
        description=(
            "MetaWorld sweep-v3: sweep the cube sideways off the table to the goal. 9-D "
            "observation (hand, cube, goal xyz), 4-D action (absolute hand target xyz + grab "
            "effort, executed by a P-controller for up to 20 simulator steps), horizon 30."
        ),
        make_base_env=partial(MetaWorldTaskEnv, "sweep-v3"),
        make_expert=SweepExpert,
        make_labeler=SweepLabeler,
        label_rules=(LabelRule("strict", partial(SweepLabeler, strict=True), _STRICT_DEPARTURE),),
        schema=SWEEP_SCHEMA,
        horizon=30,
        observation_names=tuple(f"{b}_{a}" for b in ("hand", "cube", "goal") for a in "xyz"),
        action_names=_ACTIONS,
        action_low=_ACTION_LOW,
        action_high=_ACTION_HIGH,
        expert_success_threshold=0.9,
        requirements=_REQUIREMENTS,
        dataset_version=2,  # v2: the expert's action clipped into the action box (v1 was not)
        episodes_version=2,  # ... so noisy episodes differ: v1 relabelled is not v2
        critic_features=target_minus_hand,
        action_oracle=KINEMATIC_ORACLE,
    )
)

BOXCLOSE = register_task(
    Task(
        name="boxclose",
        title="BoxClose",
        description=(
            "MetaWorld box-close-v3: grasp the lid and place it on the box. 9-D observation "
            "(hand, lid, box xyz), 4-D action (absolute hand target xyz + grab effort, "
            "executed by a P-controller for up to 20 simulator steps), horizon 30."
        ),
        make_base_env=partial(MetaWorldTaskEnv, "box-close-v3"),
        make_expert=BoxCloseExpert,
        make_labeler=BoxCloseLabeler,
        label_rules=(
            LabelRule("strict", partial(BoxCloseLabeler, strict=True), _STRICT_DEPARTURE),
        ),
        schema=BOXCLOSE_SCHEMA,
        horizon=30,
        observation_names=tuple(f"{b}_{a}" for b in ("hand", "lid", "box") for a in "xyz"),
        action_names=_ACTIONS,
        action_low=_ACTION_LOW,
        action_high=_ACTION_HIGH,
        expert_success_threshold=0.9,
        requirements=_REQUIREMENTS,
        dataset_version=2,  # v2: the expert's action clipped into the action box (v1 was not)
        episodes_version=2,  # ... so noisy episodes differ: v1 relabelled is not v2
        critic_features=target_minus_hand,
        action_oracle=KINEMATIC_ORACLE,
    )
)
