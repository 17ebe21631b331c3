"""Hammer and Relocate: the Adroit hand tasks with the paper's DAPG experts (label-rules.md §7).

Base envs: gymnasium-robotics ``AdroitHandHammer-v1`` (46-D observation, 26-D action: arm
0–1, wrist 2–3, fingers 4–25) and ``AdroitHandRelocate-v1`` (39-D, 30-D: arm translation 0–2,
arm rotation 3–5, wrist 6–7, fingers 8–29), sparse reward, actions normalised joint-position
targets in [−1, 1]. Horizon 200 (the envs' registered limit); the episode terminates on the
env's success (Hammer: nail within 1 cm of its goal; Relocate: ball within 0.1 of the target).
Each step's info adds the simulator positions the labels read and the observation does not
hold (Hammer: hammer head and nail goal; Relocate: the ball), so stored data relabels exactly.
``reset(options={"initial_state_dict": env.adroit.get_env_state()})`` restores a state (the
dict is filtered to the keys gymnasium-robotics' ``set_env_state`` accepts: its own
``get_env_state`` returns more, which it then refuses).

Experts: the DAPG policies of aravindr93/hand_dapg (Apache-2.0; ``NOTICE``), converted by
``scripts/convert_dapg_policy.py`` to ``lcgym/tasks/checkpoints/{hammer,relocate}_dapg.npz``
and run in numpy, deterministically: the Gaussian policy's mean (the reference generator
sampled it, so the expert's own actions were labelled against a random draw, label-rules §7).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import Critique, Guidance, LabelSchema, PhraseSlot, Stage
from lcgym.core.task import LabelRule, Task, Transition, TransitionLabeler, register_task
from lcgym.utils import load_checkpoint, require

CHECKPOINTS = Path(__file__).parent / "checkpoints"
CONVERT_SCRIPT = "scripts/convert_dapg_policy.py"
HORIZON = 200


@functools.cache
def _adroit_classes() -> dict[str, type]:
    require("gymnasium_robotics", "lcgym[adroit]")
    from gymnasium_robotics.envs.adroit_hand.adroit_hammer import AdroitHandHammerEnv
    from gymnasium_robotics.envs.adroit_hand.adroit_relocate import AdroitHandRelocateEnv

    return {"hammer": AdroitHandHammerEnv, "relocate": AdroitHandRelocateEnv}


@functools.cache
def joint_scale(name: str) -> tuple[np.ndarray, np.ndarray]:
    """(centre, half-range) of each actuator's joint-position target, from the MuJoCo model.

    The env maps an action a to the target centre + a · half-range of joint i (actuator i
    drives joint i, the observation's first ``nu`` entries), so (q − centre) / half-range is a
    joint position in action units.
    """
    require("mujoco", "lcgym[adroit]")
    import gymnasium_robotics
    import mujoco

    _adroit_classes()  # the requirement check
    xml = Path(gymnasium_robotics.__file__).parent / f"envs/assets/adroit_hand/adroit_{name}.xml"
    model = mujoco.MjModel.from_xml_path(str(xml))
    joints = [int(model.jnt_qposadr[j]) for j in model.actuator_trnid[:, 0]]
    if joints != list(range(model.nu)):
        raise ValueError(f"{xml.name}: actuator i does not drive qpos[i] ({joints})")
    low, high = model.actuator_ctrlrange.T
    return (low + high) / 2.0, (high - low) / 2.0


class AdroitTaskEnv(gym.Env):
    """An Adroit hand task (sparse reward) that terminates on success, with label positions
    in ``info``.

    Args:
        name: ``"hammer"`` or ``"relocate"``.
        render_mode: forwarded to gymnasium-robotics (``"rgb_array"`` renders offscreen).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 25}

    def __init__(self, name: str, render_mode: str | None = None) -> None:
        classes = _adroit_classes()
        if name not in classes:
            raise ValueError(f"unknown Adroit task {name!r}; known: {', '.join(classes)}")
        self.name = name
        self.render_mode = render_mode
        self.adroit = classes[name](reward_type="sparse", render_mode=render_mode)
        self.observation_space = spaces.Box(
            -np.inf, np.inf, shape=self.adroit.observation_space.shape, dtype=np.float64
        )
        self.action_space = spaces.Box(
            -1.0, 1.0, shape=self.adroit.action_space.shape, dtype=np.float32
        )

    def positions(self) -> dict[str, np.ndarray]:
        """Simulator positions the labels need beyond the observation (float64, (3,))."""
        a, data = self.adroit, self.adroit.data
        if self.name == "hammer":
            return {
                "head_pos": np.array(data.site_xpos[a.tool_site_id], dtype=np.float64),
                "nail_goal_pos": np.array(data.site_xpos[a.goal_site_id], dtype=np.float64),
            }
        return {"ball_pos": np.array(data.xpos[a.obj_body_id], dtype=np.float64)}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, _ = self.adroit.reset(seed=seed)
        state = (options or {}).get("initial_state_dict")
        if state is not None:
            # gymnasium-robotics' own get_env_state() has keys its set_env_state() refuses
            keys = self.adroit._state_space.spaces
            self.adroit.set_env_state({k: np.asarray(state[k], dtype=np.float64) for k in keys})
            obs = self.adroit._get_obs()
        return np.asarray(obs, dtype=np.float64), {"success": False, **self.positions()}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(
                f"{self.name} expects an action of shape {self.action_space.shape}, "
                f"got {action.shape}"
            )
        obs, _, _, _, info = self.adroit.step(np.clip(action, -1.0, 1.0))
        success = bool(info["success"])
        info = {"success": success, **self.positions()}
        return np.asarray(obs, dtype=np.float64), float(success), success, False, info

    def render(self) -> Any:
        return self.adroit.render()

    def close(self) -> None:
        self.adroit.close()


class DapgExpert:
    """A DAPG Gaussian-MLP policy's mean action, in numpy.

    ``a = (tanh(W₁ tanh(W₀ x + b₀) + b₁) W₂ᵀ + b₂) · out_scale + out_shift`` with
    ``x = (o − in_shift) / (in_scale + 1e-8)`` (mjrl's ``FCNetwork``), clipped to [−1, 1].

    Args:
        name: ``"hammer"`` or ``"relocate"`` (the committed checkpoint), or
        checkpoint: an ``.npz`` written by ``scripts/convert_dapg_policy.py``.
    """

    def __init__(self, name: str = "hammer", checkpoint: str | Path | None = None) -> None:
        path = Path(checkpoint) if checkpoint is not None else CHECKPOINTS / f"{name}_dapg.npz"
        pickle = f"<hand_dapg>/dapg/policies/{name}-v0.pickle"
        remedy = f"convert it with `python {CONVERT_SCRIPT} {pickle} {path}`"
        data = load_checkpoint(path, "DAPG expert", remedy)
        self.layers = [(data[f"w{i}"], data[f"b{i}"]) for i in range(int(data["n_layers"]))]
        self.in_shift, self.in_scale = data["in_shift"], data["in_scale"]
        self.out_shift, self.out_scale = data["out_shift"], data["out_scale"]
        self.log_std = data["log_std"]
        self.metadata = json.loads(str(data["metadata"]))

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Mean actions for observations ``(..., O)`` → ``(..., A)`` float32 in [−1, 1]."""
        hidden = (np.asarray(obs, dtype=np.float64) - self.in_shift) / (self.in_scale + 1e-8)
        for i, (weight, bias) in enumerate(self.layers):
            hidden = hidden @ weight.T + bias
            if i < len(self.layers) - 1:
                hidden = np.tanh(hidden)
        action = hidden * self.out_scale + self.out_shift
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def __call__(self, env: gym.Env) -> np.ndarray:
        return self.act(env.unwrapped.adroit._get_obs())


# ----------------------------------------------------------------- labels


def _modal(*phrases: str) -> tuple[str, ...]:
    """ "You should …" / "You need to …" sentences of each phrase, in the reference's order."""
    return tuple(f"You {m} {p}." for p in phrases for m in ("should", "need to"))


LEFT = (
    "you should turn to the left.",
    "you need to turn to the left.",
    "you should move to the left.",
    "you need to move left.",
)
RIGHT = (
    "you should turn to the right.",
    "you need to turn to the right.",
    "you should move to the right.",
    "you need to move right.",
)
UP = (
    "you should lift up.",
    "you need to lift up.",
    "you should move upward.",
    "you need to move up.",
)
DOWN = (
    "you should reach down.",
    "you need to reach down.",
    "you should move downward.",
    "you need to move down.",
)
FORWARD = (
    "you should move forward.",
    "you need to move forward.",
    "you should move toward the front.",
    "you need to move to the front.",
    "you should go forward.",
)
BACKWARD = (
    "you should move backward.",
    "you need to move backward.",
    "you should move toward the back.",
    "you need to move to the back.",
    "you should go backward.",
)
ADROIT_AXES = (
    PhraseSlot("x", ("left", "right"), (LEFT, RIGHT)),
    PhraseSlot("y", ("forward", "backward"), (FORWARD, BACKWARD)),
    PhraseSlot("z", ("up", "down"), (UP, DOWN)),
)
"""lcgym's one convention in the world frame (z up): +x "left", +y "forward", +z "up", as
Sweep, BoxClose and BlockPush. The reference mapped +x "right" for Relocate and, for Hammer,
+y "up" and +z "forward" (so "lift the hammer" told the hand to move forward; label-rules §7a)."""

HAMMER_SCHEMA = LabelSchema(
    task="hammer",
    stages=(
        Stage(
            "get",
            (
                "You should get the hammer.",
                "You need to get the hammer.",
                "You should move to the hammer.",
                "You need to reach for the hammer.",
                "You need to move to the hammer.",
            ),
            0.0,
        ),
        Stage("lift", _modal("pick up the hammer", "lift the hammer"), 1 / 3),
        Stage(
            "swing",
            (
                "You should swing the hammer to the nail.",
                "You need to swing the hammer toward the nail.",
                "You should move the hammer toward the nail.",
                "You need to move the hammer to the nail.",
            ),
            2 / 3,
        ),
        Stage(
            "hammer",
            _modal("hammer the nail into the wall", "hammer the nail in the wall"),
            1.0,
        ),
    ),
    slots=(
        *ADROIT_AXES,
        PhraseSlot(
            "pull_back",
            ("pull back",),
            (
                (
                    "you should pull back the hammer.",
                    "you need to pull the hammer.",
                    "you need to pull back the hammer.",
                    "you should pull the hammer.",
                ),
            ),
        ),
        PhraseSlot(
            "grasp",
            ("grasp",),
            (
                (
                    "you should grasp the hammer.",
                    "you need to grasp the hammer.",
                    "you need to hold the hammer.",
                    "you should grip on the hammer.",
                ),
            ),
        ),
    ),
)

RELOCATE_SCHEMA = LabelSchema(
    task="relocate",
    stages=(
        Stage("go", _modal("go to the ball", "move to the ball"), 0.0),
        Stage("grip", _modal("grip the ball", "grasp the ball"), 0.5),
        Stage("move", _modal("move the ball to the target", "carry the ball to the target"), 1.0),
    ),
    slots=(
        *ADROIT_AXES,
        PhraseSlot(
            "grasp",
            ("grasp",),
            (
                (
                    "you should grasp the ball.",
                    "you need to grasp the ball.",
                    "you should grip on the ball.",
                    "you need to grip on the ball.",
                ),
            ),
        ),
    ),
)

CLOSE = 0.14
"""<A>: good iff the RMS difference to the expert's mean action is below this."""
FOLLOW = 0.1
"""Rule "strict" <A>: the largest |shortfall or overshoot| of a_t against ê_t along the
expert's commanded joint displacement (action units)."""
OWN_ACTION = 1e-6
"""An action within this RMS of ê_t is the expert's own (actions are stored as float32)."""
ARM_WRIST_MISMATCH, FINGER_MISMATCH = 0.12, 0.14
FAR_PROGRESS = 1e-3
"""Relocate "go": the palm–ball progress (m per step) that makes a far step good regardless of
the expert (the reference: any progress ≥ 1e-4, which a random hand's jitter reaches on ~47%
of its steps)."""


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if len(x) else 0.0


def axis_phrases(direction: np.ndarray, dead_band: float) -> list[Guidance]:
    """One phrase per world axis whose component of ``direction`` exceeds ``dead_band``."""
    return [
        Guidance(slot.name, 1 if d > 0 else 2, abs(float(d)))
        for slot, d in zip(ADROIT_AXES, direction, strict=True)
        if abs(float(d)) > dead_band
    ]


class AdroitLabeler(TransitionLabeler):
    """The shared Adroit rules (label-rules §7) against the expert's **mean** action ê at s_t.

    <A> good iff RMS(a_t − ê_t) < 0.14 (per-stage overrides in the subclasses). <M> is gated by
    the mismatch δ = ê_t − a_t: the RMS of δ over the arm and over the wrist (> 0.12) gates the
    direction phrases, over the fingers (> 0.14) the grasp phrase. ``arm``, ``wrist`` and
    ``fingers`` are the action index groups; ``dead_band`` thresholds the direction vector.
    """

    arm: ClassVar[slice]
    wrist: ClassVar[slice]
    fingers: ClassVar[slice]
    dead_band: ClassVar[float]

    def close(self, t: Transition) -> bool:
        return rms(np.asarray(t.action) - np.asarray(t.expert_action)) < CLOSE

    def follows(self, t: Transition) -> bool:
        """Rule "strict": a_t commands the joints as far along the expert's commanded
        displacement c = ê_t − q_t (q_t the joints in action units) as ê_t does, within
        ``FOLLOW``: |(a_t − ê_t) · c / ‖c‖| < 0.1. One direction per step, so the share of
        noisy steps that pass falls smoothly with the noise (a 26/30-D RMS threshold is a step
        function of it)."""
        centre, half = joint_scale(self.schema.task)
        expert = np.asarray(t.expert_action, dtype=np.float64)
        commanded = expert - (np.asarray(t.obs)[: len(centre)] - centre) / half
        along = (np.asarray(t.action) - expert) @ commanded
        return abs(float(along)) < FOLLOW * max(float(np.linalg.norm(commanded)), 1e-12)

    @staticmethod
    def own(t: Transition) -> bool:
        """a_t is the expert's action ê_t."""
        return rms(np.asarray(t.action) - np.asarray(t.expert_action)) < OWN_ACTION

    def mismatch(self, t: Transition) -> tuple[bool, bool]:
        """(arm or wrist mismatch, finger mismatch) of δ = ê_t − a_t."""
        delta = np.asarray(t.expert_action, dtype=np.float64) - np.asarray(t.action)
        arm_wrist = rms(delta[self.arm]) > ARM_WRIST_MISMATCH or (
            rms(delta[self.wrist]) > ARM_WRIST_MISMATCH
        )
        return arm_wrist, rms(delta[self.fingers]) > FINGER_MISMATCH


class HammerLabeler(AdroitLabeler):
    """Hammer (§7a): get / lift / swing / hammer the nail.

    * <T> done = success or nail within 1 cm of its goal → hammer; palm > 5.5 cm from the
      hammer → get; hammer or head not above 4 cm → lift; head > 8 cm from the nail and no
      impact → swing; else hammer.
    * <A> the shared rule; in "get" after the first 5 steps, bad unless the palm–hammer
      distance fell by more than 1e-4. Fix: the reference measured ‖h₁ − p₁‖ − ‖h₀ − p₁‖ (the
      current palm twice), so with the hammer at rest every later "get" step was bad.
    * <M> with an arm/wrist mismatch, directions (dead band 0.1) toward the hammer (get),
      straight up (lift) or from the head to the nail (swing, hammer); "pull back" in the
      hammer stage before success when the nail was hit but advanced < 1 mm; "grasp" outside
      "get" with a finger mismatch.
    """

    schema = HAMMER_SCHEMA
    arm, wrist, fingers, dead_band = slice(0, 2), slice(2, 4), slice(4, 26), 0.1

    def __init__(self) -> None:
        self.t = 0

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        self.t = 0

    @staticmethod
    def done(t: Transition) -> bool:
        goal = np.asarray(t.info["nail_goal_pos"])
        return bool(t.info["success"]) or float(np.linalg.norm(t.next_obs[42:45] - goal)) < 0.01

    def stage(self, t: Transition) -> int:
        obs, head = np.asarray(t.next_obs), np.asarray(t.info["head_pos"])
        if self.done(t):
            return 3
        if np.linalg.norm(obs[33:36] - obs[36:39]) > 0.055:
            return 0
        if not (obs[38] > 0.04 and head[2] > 0.04):
            return 1
        if np.linalg.norm(head - obs[42:45]) > 0.08 and obs[45] == 0:
            return 2
        return 3

    def stalled(self, t: Transition) -> bool:
        """A "get" step after the first 5 whose palm–hammer distance fell by at most 1e-4."""
        if self.stage(t) != 0 or self.t <= 5:
            return False
        before = np.linalg.norm(t.obs[36:39] - t.obs[33:36])
        after = np.linalg.norm(t.next_obs[36:39] - t.next_obs[33:36])
        return bool(after - before > -1e-4)

    def optimal(self, t: Transition) -> bool:
        return not self.stalled(t) and self.close(t)

    def guidance(self, t: Transition) -> list[Guidance]:
        obs, head = np.asarray(t.next_obs), np.asarray(t.info["head_pos"])
        stage = self.stage(t)
        arm_wrist, fingers = self.mismatch(t)
        items: list[Guidance] = []
        if arm_wrist:
            direction = {0: obs[36:39] - obs[33:36], 1: np.array([0.0, 0.0, 1.0])}.get(
                stage, obs[42:45] - head
            )
            items += axis_phrases(direction, self.dead_band)
        stuck = obs[45] != 0 and obs[26] - t.obs[26] < 1e-3
        if stage == 3 and not self.done(t) and stuck:
            items.append(Guidance("pull_back", 1))
        if stage != 0 and fingers:
            items.append(Guidance("grasp", 1))
        return items

    def label(self, t: Transition) -> Critique:
        critique = super().label(t)
        self.t += 1
        return critique


class RelocateLabeler(AdroitLabeler):
    """Relocate (§7b): go to the ball / grip it / carry it to the target.

    * <T> near = palm within 6 cm of the ball; gripped = near, the ball above 4 cm and moving
      with the palm (‖Δball − Δpalm‖ < 5 mm); done = gripped and the ball within 5 cm of the
      target → move; not near → go; near, not gripped → grip; else move.
    * <A> the expert's own action is good (fix: the reference's go and move overrides
      labelled it bad, with corrections, when the palm or the ball did not progress); else
      go: bad if the palm–ball distance fell by less than 1e-4, good if it fell by at least
      ``FAR_PROGRESS`` (1 mm; the reference: 1e-4) with the palm still > 0.15 away, else the
      shared rule; grip: the shared rule; move: good iff the ball did not move more than 2 mm
      away from the target.
    * <M> (dead band 0.01) go: toward the ball with no progress (not on the expert's own
      action: fix, as <A>) or an arm/wrist mismatch;
      grip: toward the ball with an arm/wrist mismatch, "grasp" with a finger mismatch (the
      reference's "or not near" cannot hold there); move, before done: toward the target on
      a regression or an arm/wrist mismatch, "grasp" on a regression or a finger mismatch.
    """

    schema = RELOCATE_SCHEMA
    arm, wrist, fingers, dead_band = slice(0, 6), slice(6, 8), slice(8, 30), 0.01

    @staticmethod
    def _geometry(t: Transition) -> dict[str, Any]:
        before, after = np.asarray(t.obs), np.asarray(t.next_obs)
        palm_ball, ball_target = after[30:33], after[36:39]
        moved_ball = after[36:39] - before[36:39]  # the target is fixed
        moved_palm = after[33:36] - before[33:36]
        near = float(np.linalg.norm(palm_ball)) < 0.06
        gripped = (
            float(np.linalg.norm(moved_ball - moved_palm)) < 0.005
            and near
            and float(np.asarray(t.info["ball_pos"])[2]) > 0.04
        )
        return {
            "near": near,
            "gripped": gripped,
            "done": gripped and float(np.linalg.norm(ball_target)) < 0.05,
            "reach": float(np.linalg.norm(before[30:33]) - np.linalg.norm(palm_ball)),
            "carry": float(np.linalg.norm(before[36:39]) - np.linalg.norm(ball_target)),
            "palm_ball": float(np.linalg.norm(palm_ball)),
            "to_ball": -palm_ball,
            "to_target": -ball_target,
        }

    @staticmethod
    def _stage(g: dict[str, Any]) -> int:
        if g["done"]:
            return 2
        if not g["near"]:
            return 0
        return 2 if g["gripped"] else 1

    def stage(self, t: Transition) -> int:
        return self._stage(self._geometry(t))

    @staticmethod
    def regressed(g: dict[str, Any], stage: int) -> bool:
        """go: the palm neared the ball by less than 1e-4; carry: the ball moved > 2 mm away
        from the target."""
        return (stage == 0 and g["reach"] < 1e-4) or (stage == 2 and g["carry"] < -0.002)

    def optimal(self, t: Transition) -> bool:
        if self.own(t):
            return True
        g = self._geometry(t)
        stage = self._stage(g)
        if self.regressed(g, stage):
            return False
        if stage == 0 and g["palm_ball"] > 0.15 and g["reach"] >= FAR_PROGRESS:
            return True
        return stage == 2 or self.close(t)

    def guidance(self, t: Transition) -> list[Guidance]:
        g = self._geometry(t)
        stage = self._stage(g)
        arm_wrist, fingers = self.mismatch(t)
        items: list[Guidance] = []
        if stage == 0 and ((g["reach"] < 1e-4 and not self.own(t)) or arm_wrist):
            items += axis_phrases(g["to_ball"], self.dead_band)
        elif stage == 1:
            if arm_wrist:
                items += axis_phrases(g["to_ball"], self.dead_band)
            if fingers:
                items.append(Guidance("grasp", 1))
        elif stage == 2 and not g["done"]:
            regressed = g["carry"] < -0.002
            if regressed or arm_wrist:
                items += axis_phrases(g["to_target"], self.dead_band)
            if regressed or fingers:
                items.append(Guidance("grasp", 1))
        return items


class StrictHammerLabeler(HammerLabeler):
    """Hammer, rule "strict" (a departure): <A> good iff a_t is the expert's own action, or it
    :meth:`follows` the expert's and is not :meth:`stalled`; <T> and <M> as the paper's."""

    def optimal(self, t: Transition) -> bool:
        return self.own(t) or (self.follows(t) and not self.stalled(t))


class StrictRelocateLabeler(RelocateLabeler):
    """Relocate, rule "strict" (a departure): <A> good iff a_t is the expert's own action, or it
    :meth:`follows` the expert's and the stage did not regress (go: no progress; move: the
    ball > 2 mm further from the target); no far-away shortcut; <T> and <M> as the paper's."""

    def optimal(self, t: Transition) -> bool:
        if self.own(t):
            return True
        g = self._geometry(t)
        return self.follows(t) and not self.regressed(g, self._stage(g))


STRICT_DEPARTURE = (
    "<A> compares a_t with the expert's action along the expert's commanded joint displacement "
    "(|shortfall or overshoot| < 0.1 in action units) instead of a 0.14 RMS threshold over "
    "every joint, and keeps the paper's no-progress overrides except on the expert's own "
    "action: the paper's rule cannot rank expert, noisy and random behaviours (docs/labels.md)."
)

# ----------------------------------------------------------------- tasks

_REQUIREMENTS = ("gymnasium-robotics>=1.3", "mujoco>=3.1")


def _register(
    name: str,
    description: str,
    labeler: type[AdroitLabeler],
    strict: type[AdroitLabeler],
    observation_names: tuple[str, ...],
    act_dim: int,
    dataset_version: int,
) -> Task:
    return register_task(
        Task(
            name=name,
            title=name.capitalize(),
            description=description,
            make_base_env=functools.partial(AdroitTaskEnv, name),
            make_expert=functools.partial(DapgExpert, name),
            make_labeler=labeler,
            schema=labeler.schema,
            horizon=HORIZON,
            observation_names=observation_names,
            action_names=tuple(f"a{i}" for i in range(act_dim)),
            action_low=(-1.0,) * act_dim,
            action_high=(1.0,) * act_dim,
            expert_success_threshold=0.9,
            requirements=_REQUIREMENTS,
            dataset_version=dataset_version,
            label_rules=(LabelRule("strict", strict, STRICT_DEPARTURE),),
        )
    )


HAMMER = _register(
    "hammer",
    "Adroit AdroitHandHammer-v1 (gymnasium-robotics): a 24-DoF ShadowHand on a 2-DoF arm picks "
    "up a hammer and drives a nail into a board. 46-D observation, 26-D action (normalised "
    "joint-position targets), horizon 200, terminates on success. Expert: the DAPG policy of "
    "hand_dapg (mean action): 100% success over 100 held-out seeds, 39.8 steps per success "
    "(python studies/adroit_experts.py).",
    HammerLabeler,
    StrictHammerLabeler,
    (
        *(f"hand_qpos_{i}" for i in range(26)),
        "nail_insertion",
        *(f"hammer_{v}" for v in ("vx", "vy", "vz", "wx", "wy", "wz")),
        *(f"{body}_{v}" for body in ("palm", "hammer") for v in "xyz"),
        *(f"hammer_r{v}" for v in "xyz"),
        *(f"nail_{v}" for v in "xyz"),
        "nail_impact",
    ),
    26,
    dataset_version=0,
)

RELOCATE = _register(
    "relocate",
    "Adroit AdroitHandRelocate-v1 (gymnasium-robotics): a 24-DoF ShadowHand on a 6-DoF arm "
    "picks up a ball and carries it to a random target. 39-D observation, 30-D action "
    "(normalised joint-position targets), horizon 200, terminates on success. Expert: the "
    "DAPG policy of hand_dapg (mean action): 100% success over 100 held-out seeds, 49.3 steps "
    "per success (python studies/adroit_experts.py).",
    RelocateLabeler,
    StrictRelocateLabeler,
    (
        *(f"hand_qpos_{i}" for i in range(30)),
        *(
            f"{a}_minus_{b}_{v}"
            for a, b in (("palm", "ball"), ("palm", "target"), ("ball", "target"))
            for v in "xyz"
        ),
    ),
    30,
    dataset_version=1,  # v1: the expert's own action is never bad (v0: go/move overrides)
)
