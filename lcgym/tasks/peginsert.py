"""PegInsert: ManiSkill3 ``PegInsertionSide-v1`` with the paper's PPO expert (label-rules.md §6).

Base env: ManiSkill3's ``PegInsertionSide-v1`` (a Panda picks up a peg lying on the table and
inserts it sideways into a hole in a box; the peg's and hole's sizes are drawn per episode),
``obs_mode="state"``, control mode ``pd_joint_delta_pos`` (7 normalised arm-joint deltas +
the gripper, all in [−1, 1]; a negative gripper command closes it), the CPU simulator and, by
default, no renderer (:mod:`lcgym.tasks._maniskill_compat` makes that work without a render device).
``render_mode="rgb_array"`` renders 512×512 frames from ManiSkill's human camera with SAPIEN's
Vulkan renderer on the CPU device; with no GPU that needs Mesa ≥ 24.3's lavapipe (Debian 12:
``mesa-vulkan-drivers`` from bookworm-backports, ``make render-deps``).
Horizon 100 (ManiSkill's registered limit); the episode terminates on ManiSkill's
``success``. At the lcgym boundary observations are float64 ``(43,)`` and actions float32
``(8,)`` (ManiSkill batches torch tensors). Observation layout (ManiSkill's "state"):
``qpos[0:9] qvel[9:18] tcp_pose[18:25] peg_pose[25:32] peg_half_size[32:35]
box_hole_pose[35:42] box_hole_radius[42]``, poses as ``xyz + (qw, qx, qy, qz)``. Every reset
rebuilds the scene (ManiSkill's ``reconfigure``), so the peg and hole sizes come from the
reset seed and an episode does not depend on earlier ones. ``info["peg_grasped"]`` is
ManiSkill's ``agent.is_grasping(peg)`` (contact forces, which the observation does not hold).

Expert: the PPO actor of the label generator's repository (CHYang25/LLF-Bench, MIT;
``NOTICE``), converted by ``scripts/convert_maniskill_ppo.py`` to
``lcgym/tasks/checkpoints/peginsert_ppo.npz`` and run in numpy: the deterministic mean action
``actor_mean(obs)`` (43 → 256 → 256 → 256 → 8, tanh between layers, no observation
normalisation) clipped to [−1, 1] as ManiSkill's controller does, as the label generator used
it. It was trained on ManiSkill's GPU simulator and succeeds on only part of the seeds on the
CPU one (:class:`PpoExpert`), so the recipe keeps only its successful episodes in D_E
(``expert_successes_only``).
"""

from __future__ import annotations

import functools
import json
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import AxisSlot, Critique, Guidance, LabelSchema, PhraseSlot, Stage
from lcgym.core.task import LabelRule, Task, Transition, TransitionLabeler, register_task
from lcgym.tasks._maniskill_compat import has_render_device, neutralise_rendering
from lcgym.utils import RenderDeviceError, load_checkpoint, require

CHECKPOINT = Path(__file__).parent / "checkpoints" / "peginsert_ppo.npz"
CONVERT_SCRIPT = "scripts/convert_maniskill_ppo.py"
HORIZON = 100
OBS_DIM, ACT_DIM = 43, 8
TCP, PEG, HALF_SIZE, HOLE = slice(18, 25), slice(25, 32), slice(32, 35), slice(35, 42)


@functools.cache
def _maniskill() -> None:
    """Import ManiSkill's envs once, after neutralising SAPIEN's renderer if needed."""
    require("mani_skill", "lcgym[maniskill]")
    neutralise_rendering()
    import mani_skill.envs  # noqa: F401  (registers PegInsertionSide-v1)


def _require_render_device(render_mode: str) -> None:
    if render_mode != "rgb_array":
        raise ValueError(f"peginsert renders only 'rgb_array', got render_mode={render_mode!r}")
    if not has_render_device():
        raise RenderDeviceError(
            "peginsert cannot render: SAPIEN finds no Vulkan device (on a CPU-only machine "
            "install Mesa >= 24.3's lavapipe, e.g. `make render-deps` on Debian 12)"
        )


class PegInsertTaskEnv(gym.Env):
    """ManiSkill3 ``PegInsertionSide-v1`` on the CPU simulator as a numpy Gymnasium env.

    Args:
        render_mode: ``"rgb_array"`` renders with SAPIEN on its CPU device (needs a Vulkan
            driver: :class:`RenderDeviceError` says so if there is none); None builds no
            renderer.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None) -> None:
        _maniskill()
        if render_mode is not None:
            _require_render_device(render_mode)
        self.render_mode = render_mode
        self.maniskill = gym.make(
            "PegInsertionSide-v1",
            obs_mode="state",
            control_mode="pd_joint_delta_pos",
            sim_backend="cpu",
            render_backend="none" if render_mode is None else "cpu",
            render_mode=render_mode,
        )
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)

    @property
    def scene(self) -> Any:
        """The ManiSkill task env (its ``peg``, ``agent``, ``box_hole_pose`` …)."""
        return self.maniskill.unwrapped

    def _info(self, success: bool) -> dict[str, Any]:
        scene = self.scene
        grasped = bool(np.asarray(scene.agent.is_grasping(scene.peg)).reshape(-1)[0])
        return {"success": success, "peg_grasped": grasped}

    @staticmethod
    def _numpy(obs: Any) -> np.ndarray:
        return np.asarray(obs, dtype=np.float64).reshape(OBS_DIM)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is None:  # ManiSkill draws its own seed otherwise; keep ours in charge
            seed = int(self.np_random.integers(2**31 - 1))
        obs, _ = self.maniskill.reset(seed=seed, options={"reconfigure": True})
        self.obs = self._numpy(obs)
        return self.obs.copy(), self._info(False)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (ACT_DIM,):
            raise ValueError(
                f"peginsert expects an action of shape ({ACT_DIM},), got {action.shape}"
            )
        obs, _, _, _, info = self.maniskill.step(np.clip(action, -1.0, 1.0)[None])
        success = bool(np.asarray(info["success"]).reshape(-1)[0])
        self.obs = self._numpy(obs)
        return self.obs.copy(), float(success), success, False, self._info(success)

    def render(self) -> np.ndarray | None:
        """The current frame, uint8 ``(512, 512, 3)``, or None without a render mode."""
        if self.render_mode is None:
            return None
        frame = np.asarray(self.maniskill.render())  # (1, H, W, 3): ManiSkill batches
        return frame.reshape(frame.shape[-3:])

    def close(self) -> None:
        self.maniskill.close()


class PpoExpert:
    """The LLF-Bench PPO policy in numpy: its mean action, clipped to [−1, 1].

    ``a = clip(μ(o), −1, 1)`` with ``μ`` the actor MLP (43 → 256 → 256 → 256 → 8, tanh
    between layers), as the label generator used it. ``deterministic=False`` samples the
    trained Gaussian instead, ``clip(μ(o) + exp(log_std) · ξ, −1, 1)`` with ξ ~ N(0, I) from
    the env's seeded generator (``env.unwrapped.np_random``); it succeeds more often on the
    CPU simulator, where the mean tends to get stuck at the hole (docs/labels.md), but a
    sampled π_E(s_t) is a random draw, and <A> compared every action with it (dataset v0).

    Args:
        checkpoint: an ``.npz`` written by ``scripts/convert_maniskill_ppo.py`` (default:
            the committed one).
        deterministic: act with the mean (default) or sample the Gaussian.
    """

    def __init__(self, checkpoint: str | Path | None = None, deterministic: bool = True) -> None:
        path = Path(checkpoint) if checkpoint is not None else CHECKPOINT
        remedy = f"convert it with `python {CONVERT_SCRIPT} <LLF-Bench>/.../ckpt_2151.pt {path}`"
        data = load_checkpoint(path, "PegInsert expert", remedy)
        self.layers = [
            (data[f"w{i}"].astype(np.float64), data[f"b{i}"].astype(np.float64))
            for i in range(int(data["n_layers"]))
        ]
        self.std = np.exp(data["log_std"].astype(np.float64))
        self.metadata = json.loads(str(data["metadata"]))
        self.deterministic = deterministic

    def mean(self, obs: np.ndarray) -> np.ndarray:
        """μ(o) for observations ``(..., 43)`` → ``(..., 8)`` float64 (not clipped)."""
        hidden = np.asarray(obs, dtype=np.float64)
        for i, (weight, bias) in enumerate(self.layers):
            hidden = hidden @ weight.T + bias
            if i < len(self.layers) - 1:
                hidden = np.tanh(hidden)
        return hidden

    def act(self, obs: np.ndarray, rng: np.random.Generator | None = None) -> np.ndarray:
        """An action ``(8,)`` float32 in [−1, 1]: sampled with ``rng``, the mean without."""
        action = self.mean(obs)
        if rng is not None:
            action = action + self.std * rng.standard_normal(action.shape)
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def __call__(self, env: gym.Env) -> np.ndarray:
        base = env.unwrapped
        return self.act(base.obs, None if self.deterministic else base.np_random)


# ----------------------------------------------------------------- geometry


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions ``(w, x, y, z)``."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of a unit quaternion ``(w, x, y, z)``, static x-y-z axes."""
    w, x, y, z = q
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=np.float64) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_euler(r: np.ndarray) -> np.ndarray:
    """(roll, pitch, yaw) of a rotation matrix, the convention of :func:`quat_to_euler`."""
    return np.array(
        [
            np.arctan2(r[2, 1], r[2, 2]),
            np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)),
            np.arctan2(r[1, 0], r[0, 0]),
        ]
    )


def features(obs: np.ndarray) -> dict[str, Any]:
    """The label features of one observation (label-rules §6).

    ``L`` = ‖peg half size‖, ``v_tp`` = peg − tcp, ``v_hp`` = peg − hole, ``theta`` = the
    angle between the peg's and the hole's orientations, ``rho`` = Euler angles of
    q_peg⁻¹ ⊗ q_hole (the rotation still to make, in the peg's frame).
    """
    obs = np.asarray(obs, dtype=np.float64)
    peg, hole = obs[PEG], obs[HOLE]
    q_peg, q_hole = peg[3:] / np.linalg.norm(peg[3:]), hole[3:] / np.linalg.norm(hole[3:])
    inverse = q_peg * np.array([1.0, -1.0, -1.0, -1.0])
    return {
        "L": float(np.linalg.norm(obs[HALF_SIZE])),
        "v_tp": peg[:3] - obs[TCP][:3],
        "v_hp": peg[:3] - hole[:3],
        "theta": float(2 * np.arccos(np.clip(abs(float(q_peg @ q_hole)), 0.0, 1.0))),
        "rho": quat_to_euler(quat_mul(inverse, q_hole)),
    }


# ----------------------------------------------------------------- kinematics

PANDA_URDF = ("robots", "panda", "panda_v2.urdf")
"""ManiSkill's Panda model (under its asset directory), the robot PegInsertionSide-v1 simulates."""
ROBOT_BASE = np.array([-0.615, 0.0, 0.0])
"""The Panda's base position in PegInsertionSide-v1's world (identity orientation)."""
JOINT_DELTA = 0.1
"""rad per unit of a normalised arm action: ``pd_joint_delta_pos`` targets qpos + 0.1 · a."""


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw rotation Rz(yaw) · Ry(pitch) · Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (f(v) for v in (roll, pitch, yaw) for f in (np.cos, np.sin))
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _axis_rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues' rotation by ``angle`` about the unit ``axis``."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


@functools.cache
def panda_chain() -> tuple[tuple[np.ndarray, np.ndarray | None], ...]:
    """(joint origin 4×4, revolute axis or None for a fixed joint) from the Panda's base link
    to ``panda_hand_tcp`` (ManiSkill's TCP link), read from ManiSkill's URDF."""
    require("mani_skill", "lcgym[maniskill]")
    import mani_skill

    path = Path(mani_skill.__file__).parent.joinpath("assets", *PANDA_URDF)
    joints = {j.find("child").get("link"): j for j in ET.parse(path).getroot().iter("joint")}
    chain, link = [], "panda_hand_tcp"
    while link in joints:
        joint = joints[link]
        origin = joint.find("origin")
        transform = np.eye(4)
        transform[:3, :3] = _rpy_matrix(*(float(v) for v in origin.get("rpy", "0 0 0").split()))
        transform[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
        axis = None
        if joint.get("type") == "revolute":
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
        chain.append((transform, axis))
        link = joint.find("parent").get("link")
    return tuple(reversed(chain))


def tcp_pose(arm_qpos: np.ndarray) -> np.ndarray:
    """The TCP's world pose (4×4) at the 7 arm joint angles (forward kinematics)."""
    pose = np.eye(4)
    pose[:3, 3] = ROBOT_BASE
    angles = iter(np.asarray(arm_qpos, dtype=np.float64))
    for origin, axis in panda_chain():
        pose = pose @ origin
        if axis is not None:
            turn = np.eye(4)
            turn[:3, :3] = _axis_rotation(axis, next(angles))
            pose = pose @ turn
    return pose


def _pose(position: np.ndarray, quaternion: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = quat_to_matrix(quaternion), position
    return pose


def commanded_poses(obs: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(tcp, peg) world poses (4×4) that ``action`` commands from ``obs``: the TCP's at the
    arm's joint target qpos + ``JOINT_DELTA`` · a, the peg carried rigidly with it."""
    obs = np.asarray(obs, dtype=np.float64)
    target = obs[:7] + JOINT_DELTA * np.clip(np.asarray(action, np.float64)[:7], -1.0, 1.0)
    tcp, peg = _pose(obs[TCP][:3], obs[TCP][3:]), _pose(obs[PEG][:3], obs[PEG][3:])
    commanded = tcp_pose(target)
    return commanded, commanded @ np.linalg.inv(tcp) @ peg


# ----------------------------------------------------------------- labels

EPS = 1e-4
EXPERT_CLOSE = 0.05
"""<A>: an action within this RMS of π_E(s_t) is good (v0: 0.1, which passed every step of an
expert with noise of std 0.05, whose RMS distance is 0.05 on average)."""
ALIGN_EXIT = 0.15
"""<T>: an aligned peg stays aligned until θ reaches this (rad; it becomes aligned below 0.1)."""
HOLE_EXIT = 2.25
"""<T>: a peg at the hole stays there until ‖v_hp‖ reaches this many L (it arrives below 2L)."""
TRANSLATION_DEAD_BAND = 0.01
"""<M>: a translation item needs the expert's commanded move along its axis to reach this (m)."""
ROTATION_DEAD_BAND = 0.01
"""<M>: a rotation item needs the expert's commanded turn about its axis to reach this (rad)."""
FOLLOW = 0.1
"""Rule "strict" <A>: the largest |shortfall or overshoot| of the arm's command against the
expert's along the expert's commanded joint move, as a share of that move's length."""
OWN_ACTION = 1e-6
"""An action within this RMS of π_E(s_t) is the expert's own (actions are stored as float32)."""
FLAGS = ("reached", "gripped", "aligned", "at_hole", "inserted")


def _reasons(subject: str, verb: str, rest: str) -> tuple[str, ...]:
    return tuple(f"{subject} {v} {rest}" for v in (verb, "goes", "gets"))


TO_PEG = _reasons("the gripper", "moves", "to the peg")
AWAY_FROM_PEG = _reasons("the gripper", "moves", "away from the peg")
TO_HOLE = _reasons("the peg", "moves", "to the hole")
AWAY_FROM_HOLE = _reasons("the peg", "moves", "away from the hole")
GOOD_WORDS = ("helpful", "good", "right", "useful", "working", "correct")
BAD_WORDS = ("not good", "not right", "not helpful", "not useful", "not working", "bad", "wrong")
ROTATE = (
    "you should {direction} {degree}.",
    "you need to {direction} {degree}.",
    "you can {direction} {degree}.",
    "be sure to {direction} {degree}.",
    "make sure to {direction} {degree}.",
)


def _go(verb_phrase: str) -> tuple[str, ...]:
    return tuple(f"{v} {verb_phrase}" for v in ("Move to", "Go to", "Get to"))


PEGINSERT_SCHEMA = LabelSchema(
    task="peginsert",
    stages=(
        Stage("reach", _go("the peg."), 0.0, good_reasons=TO_PEG, bad_reasons=AWAY_FROM_PEG),
        Stage(
            "grip",
            tuple(f"{v} the peg." for v in ("Grip", "Grab", "Grasp")),
            1 / 6,
            good_reasons=TO_PEG,
            bad_reasons=AWAY_FROM_PEG,
        ),
        Stage(
            "approach_align",
            _go("the hole and align the peg to the hole."),
            2 / 6,
            good_reasons=_reasons("the peg", "moves", "to the hole and aligns with it"),
            bad_reasons=_reasons("the peg", "moves", "away from the hole and misaligns with it"),
        ),
        Stage(
            "align",
            ("Align the peg to the hole.",),
            3 / 6,
            good_reasons=("the peg aligns with the hole",),
            bad_reasons=("the peg misaligns with the hole",),
        ),
        Stage(
            "approach", _go("the hole."), 4 / 6, good_reasons=TO_HOLE, bad_reasons=AWAY_FROM_HOLE
        ),
        Stage(
            "insert",
            tuple(f"{v} the peg into the hole." for v in ("Insert", "Push", "Stick")),
            5 / 6,
            good_reasons=tuple(
                f"the peg is being {v} into the hole" for v in ("inserted", "pushed", "stuck")
            ),
            bad_reasons=tuple(
                f"the peg is being {v} from the hole"
                for v in ("pulled out", "removed", "taken out")
            ),
        ),
        Stage(
            "inserted",
            tuple(f"You have {v} the peg into the hole." for v in ("inserted", "pushed", "stuck")),
            1.0,
        ),
    ),
    slots=(
        PhraseSlot(
            "gripper",
            ("close",),
            (tuple(f"You {m} close the gripper." for m in ("should", "need to", "can")),),
        ),
        AxisSlot("x", ("to the left", "toward the left"), ("to the right", "toward the right")),
        AxisSlot("y", ("to the front", "toward the front"), ("to the back", "toward the back")),
        AxisSlot("z", ("upward", "to the top"), ("downward", "to the bottom")),
        AxisSlot(
            "roll",
            ("roll to the left", "roll toward the left"),
            ("roll to the right", "roll toward the right"),
            ROTATE,
        ),
        AxisSlot(
            "pitch",
            ("pitch to the bottom", "pitch toward the bottom"),
            ("pitch to the top", "pitch toward the top"),
            ROTATE,
        ),
        AxisSlot(
            "yaw",
            ("yaw to the left", "yaw toward the left"),
            ("yaw to the right", "yaw toward the right"),
            ROTATE,
        ),
    ),
    good_action=tuple(f"the action is {w} for the state." for w in GOOD_WORDS),
    bad_action=tuple(f"the action is {w} for the state." for w in BAD_WORDS),
)
"""Stages, reasons and pools of the reference (label-rules §6). Every guidance item follows a
positive connective. Rotation about x is called "roll", about y "pitch" and about z "yaw" (the
reference called rotation about x "pitch" and about y "roll"); the reference's S7 "…, since ."
(an empty reason) is gone: S7 has no reason."""


class PegInsertLabeler(TransitionLabeler):
    """PegInsert's rules (label-rules §6) on the features before (0) and after (1) a step.

    * Flags: reached = ‖v_tp‖ < L and |v_tp,z| < 0.02; gripped = reached, a_grip < 0 and the
      peg grasped (``info["peg_grasped"]``); aligned = gripped and θ < 0.1 rad; at hole =
      gripped and ‖v_hp‖ < 2L; inserted = ManiSkill's success, or aligned, at hole and
      ‖v_hp‖ < L + 1e-4. Fixes: the reference made "reached" require the peg to have moved
      this step (a stand-in for contact), so a peg held still dropped the label back to
      "reach"; lcgym reads the grasp from ManiSkill's contact test instead. At ManiSkill's
      success (the peg's head within 1.5 cm of the hole's centre) the peg's centre is about
      its half length + 1.5 cm from the hole, beyond L + ε, so without the success clause
      no successful episode ended on "inserted". Hysteresis (the flags of the previous step
      are the labeler's episode state, advanced by :meth:`label`): a gripped peg stays
      gripped while a_grip < 0 and either the contact test or "reached" holds (each
      flickers alone while the peg is held), an aligned one aligned until θ ≥
      ``ALIGN_EXIT``, one at the hole there until ‖v_hp‖ ≥ ``HOLE_EXIT`` · L: the expert's
      peg wobbles across the entry thresholds, which made its stage go back and forth.
    * Stages: reach (not reached), grip (reached, not gripped), approach_align (not aligned,
      not at hole), align (not aligned, at hole), approach (aligned, not at hole), insert
      (aligned, at hole, not inserted), inserted.
    * <A> bad iff: reach ‖v_tp‖ grew; grip ‖v_tp‖₁ > ‖v_tp‖₀ − ε; approach_align θ grew and
      ‖v_hp‖₁ > ‖v_hp‖₀ − ε; align θ₁ > θ₀ − ε; approach and insert ‖v_hp‖₁ > ‖v_hp‖₀ − ε;
      inserted never. Deviation (as Adroit's rule and BlockPush's expert clause): a step is
      also good when its action is within RMS ``EXPERT_CLOSE`` of π_E(s_t), the policy's
      mean action. The progress rules alone label part of the expert's own steps bad: while
      it pushes at the hole θ does not fall every step, and the peg wiggles on its way in.
    * <M> "close the gripper" in grip; translation items for the tcp (reach, grip) or the
      peg (approach_align, approach, insert), rotation items for the peg (approach_align,
      align), toward where the expert's action at s_{t+1} commands it: the arm's joint
      target q₁ + 0.1 · π_E(s_{t+1}) through the Panda's forward kinematics, the peg carried
      rigidly by the tcp. Axis i is named iff the step moved away from that commanded pose
      along it (|r_i| grew, r = commanded − actual: position in the world frame, Euler
      angles of R_peg⁻¹ · R_commanded in the peg's frame) and |r_i| at s_{t+1} is at least
      the dead band; direction sign(r_i), degree |r_i| (0.01 / 0.03). The reference named
      the axes where the peg's or tcp's error to its goal grew, pointing straight at the
      goal; the expert does not move straight (it lifts and turns the peg while carrying
      it) and jitters, so those items pointed against its next move (see docs/labels.md).
    """

    schema = PEGINSERT_SCHEMA

    def __init__(self) -> None:
        self.held = dict.fromkeys(FLAGS, False)

    def reset(self, obs: np.ndarray, info: dict[str, Any]) -> None:
        del obs, info
        self.held = dict.fromkeys(FLAGS, False)

    def flags(self, t: Transition) -> dict[str, bool]:
        """The flags at s_{t+1}, given the previous step's (:attr:`held`)."""
        f = features(t.next_obs)
        held = self.held
        reached = float(np.linalg.norm(f["v_tp"])) < f["L"] and abs(float(f["v_tp"][2])) < 0.02
        grasped = bool(t.info["peg_grasped"])
        held_on = (reached and grasped) or (held["gripped"] and (reached or grasped))
        gripped = float(t.action[-1]) < 0 and held_on
        distance = float(np.linalg.norm(f["v_hp"]))
        aligned = gripped and f["theta"] < (ALIGN_EXIT if held["aligned"] else 0.1)
        at_hole = gripped and distance < (HOLE_EXIT if held["at_hole"] else 2.0) * f["L"]
        return {
            "reached": reached,
            "gripped": gripped,
            "aligned": aligned,
            "at_hole": at_hole,
            "inserted": bool(t.info["success"])
            or (aligned and at_hole and distance < f["L"] + EPS),
        }

    def label(self, t: Transition) -> Critique:
        critique = super().label(t)
        self.held = self.flags(t)
        return critique

    def stage(self, t: Transition) -> int:
        flags = self.flags(t)
        if flags["inserted"]:
            return 6
        if flags["aligned"]:
            return 5 if flags["at_hole"] else 4
        if flags["gripped"]:
            return 3 if flags["at_hole"] else 2
        return 1 if flags["reached"] else 0

    def optimal(self, t: Transition) -> bool:
        return _rms_gap(t) < EXPERT_CLOSE or self.progressed(t)

    def progressed(self, t: Transition) -> bool:
        """The stage's progress test of :meth:`optimal` (no deviation clause)."""
        before, after = features(t.obs), features(t.next_obs)
        tp0, tp1 = np.linalg.norm(before["v_tp"]), np.linalg.norm(after["v_tp"])
        hp0, hp1 = np.linalg.norm(before["v_hp"]), np.linalg.norm(after["v_hp"])
        stage = self.stage(t)
        if stage == 0:
            return not tp1 > tp0
        if stage == 1:
            return not tp1 > tp0 - EPS
        if stage == 2:
            return not (after["theta"] > before["theta"] and hp1 > hp0 - EPS)
        if stage == 3:
            return not after["theta"] > before["theta"] - EPS
        if stage in (4, 5):
            return not hp1 > hp0 - EPS
        return True

    def guidance(self, t: Transition) -> list[Guidance]:
        stage = self.stage(t)
        items = [Guidance("gripper", 1)] if stage == 1 else []
        if stage == 6:
            return items
        tcp, peg = commanded_poses(t.next_obs, t.next_expert_action)
        body, target = (TCP, tcp) if stage in (0, 1) else (PEG, peg)
        if stage != 3:
            items += _grown(
                "xyz",
                target[:3, 3] - t.obs[body][:3],
                target[:3, 3] - t.next_obs[body][:3],
                TRANSLATION_DEAD_BAND,
            )
        if stage in (2, 3):
            turn0 = quat_to_matrix(t.obs[PEG][3:]).T @ peg[:3, :3]
            turn1 = quat_to_matrix(t.next_obs[PEG][3:]).T @ peg[:3, :3]
            items += _grown(
                ("roll", "pitch", "yaw"),
                matrix_to_euler(turn0),
                matrix_to_euler(turn1),
                ROTATION_DEAD_BAND,
            )
        return items


class StrictPegInsertLabeler(PegInsertLabeler):
    """Rule "strict" (a departure): <A> good iff a_t is the expert's own action, or it
    :meth:`follows` the expert's and makes the stage's progress; <T> and <M> as the paper's.
    The paper's deviation clause (RMS < 0.05 over 8 dimensions) is a step function of the
    noise, and its progress tests alone pass nearly half of a random policy's steps
    (docs/labels.md)."""

    def optimal(self, t: Transition) -> bool:
        return _rms_gap(t) < OWN_ACTION or (self.follows(t) and self.progressed(t))

    @staticmethod
    def follows(t: Transition) -> bool:
        """The arm commands as far along the expert's joint move c = π_E(s_t)[:7] (actions
        are joint deltas) as the expert does, within ``FOLLOW`` · ‖c‖, and the gripper the
        same way (closing or opening). One direction per step, so the share of noisy steps
        that pass falls smoothly with the noise."""
        action = np.asarray(t.action, np.float64)
        expert = np.asarray(t.expert_action, np.float64)
        move = expert[:-1]
        along = float((action[:-1] - move) @ move)
        same_grip = (action[-1] < 0) == (expert[-1] < 0)
        return same_grip and abs(along) < FOLLOW * max(float(move @ move), 1e-12)


STRICT_DEPARTURE = (
    "<A> compares the arm's command with the expert's along the expert's joint move "
    "(|shortfall or overshoot| < 0.1 of its length) and the gripper's direction with the "
    "expert's, and keeps the paper's progress tests except on the expert's own action, instead "
    "of an RMS 0.05 threshold that overrides them: under the paper's rule nearly half of a "
    "random policy's steps are good, on the progress tests alone (docs/labels.md)"
)


def _rms_gap(t: Transition) -> float:
    """RMS(a_t − π_E(s_t))."""
    gap = np.asarray(t.action, np.float64) - np.asarray(t.expert_action, np.float64)
    return float(np.sqrt(np.mean(gap**2)))


def _grown(names: Any, before: np.ndarray, after: np.ndarray, dead_band: float) -> list[Guidance]:
    """One item per axis whose residual |r_i| to the commanded pose grew and is at least
    ``dead_band``: the residual's sign, degree |r_i| at s_{t+1}."""
    return [
        Guidance(name, 1 if a >= 0 else 2, abs(float(a)))
        for name, b, a in zip(names, before, after, strict=True)
        if abs(float(a)) > abs(float(b)) and abs(float(a)) >= dead_band
    ]


# ----------------------------------------------------------------- task

OBSERVATION_NAMES = (
    *(f"qpos_{i}" for i in range(9)),
    *(f"qvel_{i}" for i in range(9)),
    *(f"{body}_{v}" for body in ("tcp", "peg") for v in ("x", "y", "z", "qw", "qx", "qy", "qz")),
    *(f"peg_half_size_{v}" for v in "xyz"),
    *(f"hole_{v}" for v in ("x", "y", "z", "qw", "qx", "qy", "qz")),
    "hole_radius",
)

PEGINSERT = register_task(
    Task(
        name="peginsert",
        title="PegInsert",
        description=(
            "ManiSkill3 PegInsertionSide-v1 on the CPU simulator: a Panda grasps a peg and "
            "inserts it sideways into a box's hole. 43-D state observation, 8-D "
            "pd_joint_delta_pos action (7 arm-joint deltas + gripper, negative closes), "
            "horizon 100, terminates on success. Expert: the label generator's PPO policy."
        ),
        make_base_env=PegInsertTaskEnv,
        make_expert=PpoExpert,
        make_labeler=PegInsertLabeler,
        label_rules=(LabelRule("strict", StrictPegInsertLabeler, STRICT_DEPARTURE),),
        schema=PEGINSERT_SCHEMA,
        horizon=HORIZON,
        observation_names=OBSERVATION_NAMES,
        action_names=(*(f"joint_{i}_delta" for i in range(7)), "gripper"),
        action_low=(-1.0,) * ACT_DIM,
        action_high=(1.0,) * ACT_DIM,
        expert_success_threshold=0.5,
        requirements=("mani-skill>=3.0",),
        # v1: the expert's mean action (v0 sampled it and <A> compared with the draw), <M>
        # toward the expert's commanded move, <T> hysteresis (docs/labels.md)
        dataset_version=1,
        episodes_version=1,  # the expert acts with its mean, so its episodes changed
    )
)
