"""BlockPush: push two blocks into two targets, in either order (label-rules.md §5).

The paper's BlockPush is diffusion_policy's ``BlockPushMultimodal`` (from IBC, Florence et
al. 2021): an xArm6 with a suction-cup pusher pointing down at a fixed height pushes two 4 cm
blocks into two square target zones on a table, in PyBullet. lcgym builds the scene itself
(primitive shapes; only ``pybullet_data``'s xArm6 URDF is loaded) and follows the original's
numbers: 240 Hz physics, 10 Hz control (24 physics steps per control step), IK once per
control step, position-controlled joints (force 1200), the pusher held by a fixed constraint
(force 50), blocks of 10 g with friction 1.0, goal tolerance 0.05 (diffusion_policy's).

Observation (16-D, this order): block xy, block yaw, block2 xy, block2 yaw, effector xy,
effector-target xy, target xy, target yaw, target2 xy, target2 yaw. Action (2-D): the
**absolute** xy target of the effector (the paper's "absolute x and y pose"), clipped to the
workspace x ∈ [0.15, 0.7], y ∈ [−0.5, 0.5]. One action runs the label generator's
controller (label-rules §5): up to 20 control steps (at least one), each moving the commanded
effector target by its remaining distance to the action (scaled by 0.1 when that exceeds
3 cm), until the measured effector is within 1 cm of the action on both axes. (The reference
added the *measured* effector's error to the commanded target; the commanded target then
settles off the action by the effector's tracking lag, and the oracle, which plans from the
commanded target, never sees its 1 mm waypoint tolerance met.) Horizon 350 actions; the
episode terminates on success (each block within 0.05 of a different target);
``info["blocks_in_targets"]`` gives partial success.

Reset (diffusion_policy's layout): blocks at x = 0.4 ± 0.1, y = −0.2 ± 0.15, at least 0.1
apart along x; targets side by side at x ≈ 0.4 ± 0.12 (which one is left is random),
y ≈ 0.2, yaw π ± π/30; the arm starts at (0.3, −0.4). All draws use the env's seeded
generator. Deviations from the original, each a fix: block yaw uniform on [0, π/2) (the
original's ``uniform(π)`` drew from (1, π]; a square's orientations are all covered either
way); blocks placed at rest height instead of 2 cm into the floor; yaws reported folded by the
square's 4-fold symmetry into [−π/4, π/4) (the original's ``mod π`` split the targets' π ±
π/30 into values near 0 and near π).

Expert: IBC's multimodal oriented-push oracle (``MultimodalOrientedPushOracle``), re-written
from its description: choose one of the four (block, target) orders at reset; approach a point
5 cm behind the block on the block→target line, then 3 cm, then push from 1 cm; circle the
block (2.5 cm radius) when the block's yaw error exceeds 0.2 rad until it is below 0.03;
after the first block is in (0.04) return to the first pre-block point and the start point,
then do the second. Steps capped at 0.03 (moving), 0.035 (pushing), 0.015 (orienting). It
plans from the commanded effector target, as the original; its absolute target is that
target plus its step. A waypoint counts as reached when the *measured* effector is within
the controller's 1 cm of it on both axes (the original: the commanded target within 1 mm,
which a noisy execution moves off every step, so no noisy episode ever left its first phase).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import AxisSlot, ConnectiveRule, Guidance, LabelSchema, Stage
from lcgym.core.task import Task, Transition, TransitionLabeler, register_task
from lcgym.utils import require

WORKSPACE_LOW = (0.15, -0.5)
WORKSPACE_HIGH = (0.7, 0.5)
EFFECTOR_HEIGHT = 0.06
START_XY = (0.3, -0.4)
INITIAL_JOINTS = (-0.92546, 0.69908, -1.10663, 0.00067, 0.39880, -4.06340)
"""xArm6 joints 1–6 at the start pose (IBC's ``INITIAL_JOINT_POSITIONS``, to 5 digits)."""
SIM_HZ, CONTROL_HZ = 240, 10
JOINT_FORCE = 1200.0
PUSHER_FORCE = 50.0
BLOCK_HALF = 0.02
BLOCK_MASS = 0.01
BLOCK_INERTIA = 8e-6
"""Bullet's box inertia m(a² + b²)/12 scaled by the original's ``inertia_scaling`` 3."""
GOAL_TOLERANCE = 0.05
SETTLE_STEPS = 100
EFFECTOR_LINK = 6
IK_ITERATIONS = 100
OBSERVATION_NAMES = (
    *(f"{body}_{v}" for body in ("block", "block2") for v in ("x", "y", "yaw")),
    *(f"{point}_{v}" for point in ("effector", "effector_target") for v in ("x", "y")),
    *(f"{body}_{v}" for body in ("target", "target2") for v in ("x", "y", "yaw")),
)
OBS_DIM = len(OBSERVATION_NAMES)


def fold_yaw(yaw: float | np.ndarray) -> Any:
    """A square's yaw modulo its 4-fold symmetry, in [−π/4, π/4)."""
    return (np.asarray(yaw) + math.pi / 4) % (math.pi / 2) - math.pi / 4


@functools.cache
def _pybullet() -> tuple[Any, Any]:
    require("pybullet", "lcgym[blockpush]")
    import pybullet
    import pybullet_data

    return pybullet, pybullet_data


class BlockPushScene:
    """The PyBullet world: table, xArm6, pusher, two blocks, two (visual) target zones.

    DIRECT mode, no rendering while stepping. Collision filtering: the arm's links collide
    with nothing (they stay above the 4 cm blocks); the pusher collides with the blocks only;
    the blocks collide with the table and each other.
    """

    def __init__(self) -> None:
        self.p, data = _pybullet()
        self.data_path = data.getDataPath()
        self.client = self.p.connect(self.p.DIRECT)
        self.build()

    def build(self) -> None:
        """A fresh world with the arm at its start joints (every reset: Bullet's saveState /
        restoreState left differences of 1e-5 m between the first and later episodes)."""
        p, c = self.p, self.client
        p.resetSimulation(physicsClientId=c)
        p.setGravity(0, 0, -9.8, physicsClientId=c)
        p.setTimeStep(1.0 / SIM_HZ, physicsClientId=c)
        p.setPhysicsEngineParameter(numSolverIterations=50, physicsClientId=c)
        table = p.createCollisionShape(p.GEOM_BOX, halfExtents=[1.0, 1.0, 0.005], physicsClientId=c)
        self.table = p.createMultiBody(0, table, basePosition=[0.35, 0, -0.006], physicsClientId=c)
        p.changeDynamics(self.table, -1, lateralFriction=1.0, physicsClientId=c)
        workspace = p.createVisualShape(
            p.GEOM_BOX, halfExtents=[0.25, 0.5, 0.0005], rgbaColor=[0.2, 0.2, 0.2, 1],
            physicsClientId=c,
        )  # fmt: skip
        p.createMultiBody(0, -1, workspace, [0.35, 0, -0.0005], physicsClientId=c)
        self.arm = p.loadURDF(
            f"{self.data_path}/xarm/xarm6_robot.urdf", [0, 0, 0], useFixedBase=True,
            physicsClientId=c,
        )  # fmt: skip
        self.joints = list(range(1, 7))
        for link in range(-1, p.getNumJoints(self.arm, physicsClientId=c)):
            p.setCollisionFilterGroupMask(self.arm, link, 0, 0, physicsClientId=c)
        for joint, q in zip(self.joints, INITIAL_JOINTS, strict=True):
            p.resetJointState(self.arm, joint, q, physicsClientId=c)
            p.changeDynamics(self.arm, joint, linearDamping=0, angularDamping=0, physicsClientId=c)
        self.pusher = self._make_pusher()
        self.blocks = [self._make_block(rgba) for rgba in ((1, 0.34, 0.35, 1), (0.34, 1, 0.35, 1))]
        self.targets = [self._make_zone(rgba) for rgba in ((0, 1, 0, 1), (1, 0, 0, 1))]
        self.down = p.getQuaternionFromEuler([0, math.pi, 0])

    def _make_pusher(self) -> int:
        """The suction head (5 mm radius, 3 cm) with its 1 mm tip below, fixed to link 6.

        Placed as measured on the original at a 0.06 m effector target: the head spans
        0.028–0.058 m (its centre 2.72 cm below link 6's centre of mass), the tip reaches down
        to 0.015 m; the constraint keeps that pose relative to link 6.
        """
        p, c = self.p, self.client
        head = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.005, height=0.03, physicsClientId=c)
        tip = p.createCollisionShape(p.GEOM_CYLINDER, radius=0.001, height=0.028, physicsClientId=c)
        link6 = p.getLinkState(self.arm, EFFECTOR_LINK, physicsClientId=c)
        position = [link6[0][0], link6[0][1], link6[0][2] - 0.0272]
        grey = [0.6, 0.6, 0.6, 1]
        head_visual = p.createVisualShape(
            p.GEOM_CYLINDER, radius=0.005, length=0.03, rgbaColor=grey, physicsClientId=c
        )
        tip_visual = p.createVisualShape(
            p.GEOM_CYLINDER, radius=0.001, length=0.028, rgbaColor=grey, physicsClientId=c
        )
        body = p.createMultiBody(
            0.1, head, head_visual, position,
            linkMasses=[0.1], linkCollisionShapeIndices=[tip], linkVisualShapeIndices=[tip_visual],
            linkPositions=[[0, 0, -0.0136]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[p.JOINT_FIXED], linkJointAxis=[[0, 0, 1]],
            physicsClientId=c,
        )  # fmt: skip
        inverse = p.invertTransform(link6[0], link6[1])
        offset, rotation = p.multiplyTransforms(*inverse, position, [0, 0, 0, 1])
        constraint = p.createConstraint(
            self.arm, EFFECTOR_LINK, body, -1, p.JOINT_FIXED, [0, 0, 0],
            parentFramePosition=offset, childFramePosition=[0, 0, 0],
            parentFrameOrientation=rotation, physicsClientId=c,
        )  # fmt: skip
        p.changeConstraint(constraint, maxForce=PUSHER_FORCE, physicsClientId=c)
        for link in (-1, 0):
            p.setCollisionFilterGroupMask(body, link, 2, 1, physicsClientId=c)
            p.changeDynamics(
                body, link, lateralFriction=1.0, rollingFriction=1e-4, physicsClientId=c
            )
        return body

    def _make_block(self, rgba: tuple[float, ...]) -> int:
        p, c = self.p, self.client
        half = [BLOCK_HALF] * 3
        shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=c)
        visual = p.createVisualShape(
            p.GEOM_BOX, halfExtents=half, rgbaColor=rgba, physicsClientId=c
        )
        block = p.createMultiBody(
            BLOCK_MASS, shape, visual, [0.4, 0, BLOCK_HALF], physicsClientId=c
        )
        p.changeDynamics(
            block, -1, lateralFriction=1.0, rollingFriction=1e-4,
            localInertiaDiagonal=[BLOCK_INERTIA] * 3, physicsClientId=c,
        )  # fmt: skip
        p.setCollisionFilterGroupMask(block, -1, 1, 3, physicsClientId=c)
        return block

    def _make_zone(self, rgba: tuple[float, ...]) -> int:
        """A 12 cm square outline (6 mm walls), visual only: targets cannot be touched."""
        p, c = self.p, self.client
        walls = [((0.057, 0, 0), (0.003, 0.06, 0.0005)), ((-0.057, 0, 0), (0.003, 0.06, 0.0005))]
        walls += [((0, 0.057, 0), (0.06, 0.003, 0.0005)), ((0, -0.057, 0), (0.06, 0.003, 0.0005))]
        visual = p.createVisualShapeArray(
            shapeTypes=[p.GEOM_BOX] * 4,
            halfExtents=[w[1] for w in walls],
            visualFramePositions=[w[0] for w in walls],
            rgbaColors=[rgba] * 4,
            physicsClientId=c,
        )
        return p.createMultiBody(0, -1, visual, [0.4, 0.2, 0.0], physicsClientId=c)

    # ------------------------------------------------------------------ state

    def effector(self) -> np.ndarray:
        """Measured effector xy (link 6's centre of mass, as the original reads it)."""
        state = self.p.getLinkState(self.arm, EFFECTOR_LINK, physicsClientId=self.client)
        return np.array(state[0][:2], dtype=np.float64)

    def pose(self, body: int) -> tuple[np.ndarray, float]:
        """xy and yaw (unfolded) of a body's base."""
        position, quaternion = self.p.getBasePositionAndOrientation(
            body, physicsClientId=self.client
        )
        yaw = self.p.getEulerFromQuaternion(quaternion)[2]
        return np.array(position[:2], dtype=np.float64), float(yaw)

    def place(self, body: int, xy: np.ndarray, yaw: float, z: float) -> None:
        quaternion = self.p.getQuaternionFromEuler([0, 0, yaw])
        self.p.resetBasePositionAndOrientation(
            body, [float(xy[0]), float(xy[1]), z], quaternion, physicsClientId=self.client
        )

    def command(self, target_xy: np.ndarray) -> None:
        """IK for the effector at (x, y, 0.06) pointing down; drive the joints there."""
        p, c = self.p, self.client
        rest = [s[0] for s in p.getJointStates(self.arm, self.joints, physicsClientId=c)]
        q = p.calculateInverseKinematics(
            self.arm, EFFECTOR_LINK, [float(target_xy[0]), float(target_xy[1]), EFFECTOR_HEIGHT],
            self.down, lowerLimits=[-17] * 6, upperLimits=[17] * 6, jointRanges=[17] * 6,
            restPoses=[0, 0, *rest[2:]], maxNumIterations=IK_ITERATIONS, residualThreshold=1e-10,
            physicsClientId=c,
        )  # fmt: skip
        p.setJointMotorControlArray(
            self.arm, self.joints, p.POSITION_CONTROL, targetPositions=q,
            forces=[JOINT_FORCE] * 6, physicsClientId=c,
        )  # fmt: skip

    def simulate(self, steps: int) -> None:
        for _ in range(steps):
            self.p.stepSimulation(physicsClientId=self.client)

    def close(self) -> None:
        if self.client >= 0:
            self.p.disconnect(physicsClientId=self.client)
            self.client = -1


class BlockPushTaskEnv(gym.Env):
    """BlockPushMultimodal with the 16-D observation and absolute-target actions.

    Args:
        max_substeps: control steps per action at most (the label generator's 20).
        tolerance: stop once the effector is this close to the target on both axes.
        slow_down: scale of the commanded step when the error exceeds ``slow_radius``.
        slow_radius: error norm above which the step is scaled down.
        render_mode: ``"rgb_array"`` renders with PyBullet's TinyRenderer (no GPU).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        max_substeps: int = 20,
        tolerance: float = 0.01,
        slow_down: float = 0.1,
        slow_radius: float = 0.03,
        render_mode: str | None = None,
    ) -> None:
        self.max_substeps, self.tolerance = max_substeps, tolerance
        self.slow_down, self.slow_radius = slow_down, slow_radius
        self.render_mode = render_mode
        self.scene = BlockPushScene()
        self.low = np.array(WORKSPACE_LOW, dtype=np.float64)
        self.high = np.array(WORKSPACE_HIGH, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = spaces.Box(
            self.low.astype(np.float32), self.high.astype(np.float32), dtype=np.float32
        )
        self.effector_target = np.array(START_XY, dtype=np.float64)
        self.target_poses = [(np.zeros(2), 0.0), (np.zeros(2), 0.0)]
        self.control_steps = 0
        """Control steps (10 Hz) run by the last action."""

    # ----------------------------------------------------------------- layout

    def _sample_blocks(self) -> list[tuple[np.ndarray, float]]:
        rng = self.np_random
        first = np.array([0.4, -0.2]) + rng.uniform(-1, 1, 2) * (0.1, 0.15)
        second = first
        while abs(second[0] - first[0]) <= 0.1:  # the original's x-only separation
            second = np.array([0.4, -0.2]) + rng.uniform(-1, 1, 2) * (0.1, 0.15)
        return [(xy, float(rng.uniform(0, math.pi / 2))) for xy in (first, second)]

    def _sample_targets(self) -> list[tuple[np.ndarray, float]]:
        rng = self.np_random
        side = 0.12 * (1.0 if rng.integers(2) else -1.0)
        poses = []
        for sign in (1.0, -1.0):
            xy = np.array([0.4 + sign * side, 0.2]) + rng.uniform(-1, 1, 2) * (0.005, 0.0075)
            poses.append((xy, float(math.pi + rng.uniform(-math.pi / 30, math.pi / 30))))
        return poses

    # ------------------------------------------------------------------ gym API

    def observation(self) -> np.ndarray:
        """The 16-D observation (module docstring order)."""
        scene = self.scene
        parts: list[Any] = []
        for block in scene.blocks:
            xy, yaw = scene.pose(block)
            parts += [xy, [fold_yaw(yaw)]]
        parts += [scene.effector(), self.effector_target]
        for xy, yaw in self.target_poses:
            parts += [xy, [fold_yaw(yaw)]]
        return np.concatenate(parts).astype(np.float64)

    def _info(self, obs: np.ndarray) -> dict[str, Any]:
        placed = blocks_in_targets(obs)
        return {"success": placed == 2, "blocks_in_targets": placed}

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        scene = self.scene
        scene.build()
        self.effector_target = np.array(START_XY, dtype=np.float64)
        scene.command(self.effector_target)
        for body, (xy, yaw) in zip(scene.blocks, self._sample_blocks(), strict=True):
            scene.place(body, xy, yaw, BLOCK_HALF - 0.001)
        self.target_poses = self._sample_targets()
        for body, (xy, yaw) in zip(scene.targets, self.target_poses, strict=True):
            scene.place(body, xy, yaw, 0.0)
        scene.simulate(SETTLE_STEPS)
        self.control_steps = 0
        obs = self.observation()
        return obs, self._info(obs)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"BlockPush expects an action of shape (2,), got {action.shape}")
        goal = np.clip(action, self.low, self.high)
        scene = self.scene
        substeps = SIM_HZ // CONTROL_HZ
        for k in range(self.max_substeps):
            if k > 0 and np.max(np.abs(goal - scene.effector())) < self.tolerance:
                break
            error = goal - self.effector_target
            if np.linalg.norm(error) > self.slow_radius:
                error = self.slow_down * error
            self.effector_target = self.effector_target + error
            scene.command(self.effector_target)
            scene.simulate(substeps)
            self.control_steps = k + 1
        obs = self.observation()
        info = self._info(obs)
        return obs, float(info["success"]), bool(info["success"]), False, info

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        p, c = self.scene.p, self.scene.client
        view = p.computeViewMatrix([1.0, 0.0, 0.75], [0.2929, 0.0, 0.0429], [-0.7071, 0, 0.7071])
        projection = p.computeProjectionMatrixFOV(50.07, 320 / 240, 0.01, 10.0)
        _, _, rgba, _, _ = p.getCameraImage(
            320, 240, view, projection, renderer=p.ER_TINY_RENDERER, physicsClientId=c
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(240, 320, 4)[..., :3]

    def close(self) -> None:
        self.scene.close()


# ----------------------------------------------------------------- observation views


def blocks(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return obs[0:2], obs[3:5]


def targets(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return obs[10:12], obs[13:15]


def blocks_in_targets(obs: np.ndarray, tolerance: float = GOAL_TOLERANCE) -> int:
    """How many blocks are in a target: 2 only when each is in a different one."""
    closest = []
    for block in blocks(obs):
        distances = [float(np.linalg.norm(block - t)) for t in targets(obs)]
        k = int(np.argmin(distances))
        closest.append(k if distances[k] < tolerance else -1)
    placed = sum(k >= 0 for k in closest)
    if placed == 2 and closest[0] == closest[1]:
        return 1
    return placed


def occupied_targets(obs: np.ndarray, tolerance: float = GOAL_TOLERANCE) -> int:
    """N of label-rules §5: targets with any block within the tolerance."""
    return sum(
        any(float(np.linalg.norm(b - t)) < tolerance for b in blocks(obs)) for t in targets(obs)
    )


# ----------------------------------------------------------------- expert

PHASES = (
    "move_to_pre_block",
    "return_to_first_preblock",
    "return_to_origin",
    "move_to_block",
    "push_block",
    "orient_block_left",
    "orient_block_right",
)
RETREAT = ("return_to_first_preblock", "return_to_origin")
"""The phases that leave the first block for the second (none of them pushes)."""
ORDERS = ((0, 0, 1, 1), (0, 1, 1, 0), (1, 0, 0, 1), (1, 1, 0, 0))
"""(first block, first target, second block, second target) of each of the four orders."""


def _unit(v: np.ndarray) -> np.ndarray:
    norm = float(np.linalg.norm(v))
    return v / norm if norm > 0 else v


def _rotate(v: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


class BlockPushExpert:
    """IBC's multimodal oriented-push oracle (module docstring), as absolute targets.

    Args:
        switch_tolerance: first block-target distance at which it turns to the second block.
        orient_threshold: yaw error (rad) above which it circles the block to re-orient it.
        flat_enough: yaw error below which re-orienting stops.
    """

    def __init__(
        self,
        switch_tolerance: float = 0.04,
        orient_threshold: float = 0.2,
        flat_enough: float = 0.03,
        reach_tolerance: float = 0.01,
    ) -> None:
        self.switch_tolerance, self.reach_tolerance = switch_tolerance, reach_tolerance
        self.orient_threshold, self.flat_enough = orient_threshold, flat_enough
        self.order = ORDERS[0]
        self.reset(None, None)

    def reset(self, env: gym.Env | None, seed: int | None) -> None:
        """New episode: draw the order from the env's seeded generator, start phase 0."""
        del seed
        if env is not None:
            self.order = ORDERS[int(env.np_random.integers(4))]
        self.phase = 0
        self.switched = False
        self.origin: np.ndarray | None = None
        self.first_preblock: np.ndarray | None = None

    @property
    def current(self) -> tuple[int, int]:
        """(block, target) indices being worked on."""
        o = self.order
        return (o[2], o[3]) if self.switched else (o[0], o[1])

    def plan(self, obs: np.ndarray) -> np.ndarray:
        """The oracle's xy step from the commanded effector target (capped), one call."""
        first_block, first_target = blocks(obs)[self.order[0]], targets(obs)[self.order[1]]
        if not self.switched and np.linalg.norm(first_block - first_target) < self.switch_tolerance:
            self.switched, self.phase = True, PHASES.index("return_to_first_preblock")
        b, t = self.current
        block, target = blocks(obs)[b], targets(obs)[t]
        block_yaw = float(obs[2 if b == 0 else 5])
        ee, effector = obs[8:10], obs[6:8]

        def reached(point: np.ndarray) -> bool:
            return bool(np.max(np.abs(point - effector)) < self.reach_tolerance)

        if self.origin is None:
            self.origin = ee.copy()
        direction = _unit(target - block)
        error = float(fold_yaw(math.atan2(direction[1], direction[0]) - block_yaw))
        behind = {d: block - d * direction for d in (0.05, 0.03, 0.01)}
        step, speed, start = np.zeros(2), 0.3, self.phase
        # the original evaluates its phases as a chain of ifs: one call may pass several
        if self.phase == 0:
            step = behind[0.05] - ee
            if self.first_preblock is None:
                self.first_preblock = behind[0.05].copy()
            if reached(behind[0.05]):
                self.phase = 3
        if self.phase == 1:
            waypoint = self.first_preblock if self.first_preblock is not None else self.origin
            step = waypoint - ee
            if reached(waypoint):
                self.phase = 2
        if self.phase == 2:
            step = self.origin - ee
            if reached(self.origin):
                self.phase = 0
        if self.phase == 3:
            step = behind[0.03] - ee
            if start != 0:  # the original keeps 0.3 when it got here from phase 0 this call
                speed = 0.35
            if reached(behind[0.03]):
                self.phase = 4
            if error > self.orient_threshold:
                self.phase = 5
            elif error < -self.orient_threshold:
                self.phase = 6
        if self.phase == 4:
            step, speed = behind[0.01] - ee, 0.35
            if abs(error) > self.orient_threshold:
                self.phase = 0
        if self.phase in (5, 6):
            sign = 1.0 if self.phase == 5 else -1.0
            away = _unit(ee - block)
            step = block + 0.025 * _rotate(away, sign * 0.2) - ee
            speed = 0.15
            if (self.phase == 5 and error < self.flat_enough) or (
                self.phase == 6 and error > -self.flat_enough
            ):
                self.phase = 0
        cap = speed / CONTROL_HZ
        norm = float(np.linalg.norm(step))
        return step * (cap / norm) if norm > cap else step

    def __call__(self, env: gym.Env) -> np.ndarray:
        obs = env.observation()
        return (obs[8:10] + self.plan(obs)).astype(np.float32)

    def label_features(self, env: gym.Env) -> dict[str, np.ndarray]:
        """What the <T>/<A> rules read from the oracle after its last call."""
        del env
        b, t = self.current
        origin = self.origin if self.origin is not None else np.zeros(2)
        preblock = self.first_preblock if self.first_preblock is not None else origin
        return {
            "expert_plan": np.array([b, t, self.phase], dtype=np.float64),
            "expert_waypoints": np.concatenate([preblock, origin]).astype(np.float64),
        }


# ----------------------------------------------------------------- modes (issue 33 §5)


def first_push(observations: np.ndarray, threshold: float = 0.01) -> tuple[int, int]:
    """(block, t): the block (0 or 1) that first moves more than ``threshold`` (m) from where
    it started in an episode's observations (T, 16), the farther one if both cross at the same
    step, and the first observation index t at which it has; (-1, T) if neither does."""
    start = np.stack(blocks(observations[0]))
    for t, obs in enumerate(observations[1:], start=1):
        moved = np.linalg.norm(np.stack(blocks(obs)) - start, axis=1)
        if moved.max() > threshold:
            return int(np.argmax(moved)), t
    return -1, len(observations)


def pre_block_points(obs: np.ndarray) -> np.ndarray:
    """(4, 2): for each of :data:`ORDERS`, the point 5 cm behind its first block on the line
    from its first target (the oracle's phase-0 waypoint)."""
    points = []
    for block_index, target_index, *_ in ORDERS:
        block, target = blocks(obs)[block_index], targets(obs)[target_index]
        points.append(block - 0.05 * _unit(target - block))
    return np.stack(points)


def undecided(obs: np.ndarray, margin: float = 0.05) -> bool:
    """Whether the commanded effector is farther than ``margin`` from every order's pre-block
    point: there the oracle of every order is still approaching its waypoint (phase 0), so
    :func:`order_steps` are exactly the valid steps (nearer, the oracle has begun its push)."""
    distances = np.linalg.norm(pre_block_points(obs) - obs[8:10], axis=1)
    return bool(distances.min() > margin)


def order_steps(obs: np.ndarray) -> np.ndarray:
    """(4, 2): the oracle's xy step from ``obs`` for each of :data:`ORDERS`, each from a fresh
    oracle (phase 0): the valid modes of an :func:`undecided` state in which no block has been
    pushed yet. A policy's step is its action minus the commanded effector target
    ``obs[8:10]``."""
    steps = []
    for order in ORDERS:
        expert = BlockPushExpert()
        expert.order = order
        steps.append(expert.plan(obs))
    return np.stack(steps)


def between_modes(step: np.ndarray, modes: np.ndarray) -> tuple[float, bool]:
    """(distance (m) of a policy's xy step to the nearest of ``modes`` (K, 2), whether the
    step is nearer the modes' mean than any mode: the average of valid pushes that an MSE
    policy regresses to where the demonstrations disagree)."""
    nearest = float(np.linalg.norm(modes - step, axis=1).min())
    return nearest, float(np.linalg.norm(modes.mean(axis=0) - step)) < nearest


# ----------------------------------------------------------------- labels

BLOCKPUSH_AXES = (
    AxisSlot("x", ("to the left", "toward the left"), ("to the right", "toward the right")),
    AxisSlot("y", ("to the front", "toward the front"), ("to the back", "toward the back")),
)
"""lcgym's shared convention (+x "left", +y "front", as Sweep and BoxClose); the reference
generator named +x "right" for BlockPush only (label-rules §8)."""

BLOCKPUSH_SCHEMA = LabelSchema(
    task="blockpush",
    stages=(
        Stage("reach first", ("Move to the first block.",), 0.0),
        Stage("push first", ("Push the first block to the first target.",), 1 / 3),
        Stage("reach second", ("Move to the second block.",), 2 / 3),
        Stage("push second", ("Push the second block to the second target.",), 1.0),
    ),
    slots=BLOCKPUSH_AXES,
    connectives=ConnectiveRule(
        a_good="positive", a_bad="positive", m_good_first="negative", m_good_rest="negative"
    ),
)

NEAR = 0.06
PROGRESS_MARGIN = 0.001
"""A distance must fall by more than this (1 mm) to count as progress: a pusher held at the
workspace's edge jitters by micrometres, which the reference's strict ``<`` read as progress."""


ON_PLAN = 0.035
"""The oracle's largest step (0.35 m/s while pushing, at 10 Hz): <A> credits the stage's
progress only to a step that ends this close to the oracle's target. A uniformly random target
lands nearer the block than the effector was about half the time, so progress alone cannot
tell random pushing from the oracle's (docs/labels.md)."""


def _closer(points: tuple[np.ndarray, np.ndarray], goal_before: Any, goal_after: Any) -> bool:
    """Whether a point's distance to a goal fell by more than :data:`PROGRESS_MARGIN`."""
    after = np.linalg.norm(goal_after - points[1])
    return bool(after < np.linalg.norm(goal_before - points[0]) - PROGRESS_MARGIN)


class BlockPushLabeler(TransitionLabeler):
    """<T> from occupied targets and the oracle's current block, <A> progress, <M> axes (§5).

    * <T>: N targets occupied; near = effector within 0.06 of the current block while the
      oracle is not retreating (:data:`RETREAT`). N = 0: "push first" if near, else "reach
      first"; N = 1: "push second" if near and the current block is not yet in its target,
      else "reach second"; N = 2: "push second" (the reference kept the previous stage
      index there).
    * <A> good iff the effector closed in on π_E(s_t) (by more than 1 mm, or to within
      ``reach_tolerance``), or the step ends within :data:`ON_PLAN` of π_E(s_t) and made the
      stage's progress (a distance fell by more than 1 mm; the reference had no margin):
      reach first — the effector to the current block; push first and push second — the
      current block to its target; reach second — the effector to the oracle's waypoint
      (first pre-block point / start point while retreating) or to the current block.
    * <M> the reference's r = π_E(s_t) − p₁ (the expert's target at s_t minus the effector
      after the step); axis i is mentioned iff |r_i| ≥ ``axis_dead_band`` (the controller's
      1 cm tolerance), direction from sign(r_i). The reference mentioned an axis whenever the
      effector's coordinate decreased. π_E(s_t), not π_E(s_{t+1}) as for Sweep and BoxClose:
      the oracle plans from the commanded target, so π_E(s_{t+1}) always lies within 3.5 cm
      of the effector and says nothing about the step just taken.
    """

    schema = BLOCKPUSH_SCHEMA

    def __init__(self, axis_dead_band: float = 0.01, reach_tolerance: float = 0.01) -> None:
        self.axis_dead_band = axis_dead_band
        self.reach_tolerance = reach_tolerance

    @staticmethod
    def _plan(t: Transition) -> tuple[int, int, int]:
        b, tt, phase = (int(v) for v in t.info["expert_plan"])
        return b, tt, phase

    def stage(self, t: Transition) -> int:
        obs = np.asarray(t.next_obs)
        b, tt, phase = self._plan(t)
        occupied = occupied_targets(obs)
        near = float(np.linalg.norm(blocks(obs)[b] - obs[6:8])) < NEAR
        near = near and PHASES[phase] not in RETREAT
        if occupied == 0:
            return 1 if near else 0
        if occupied >= 2:
            return 3
        placed = float(np.linalg.norm(targets(obs)[tt] - blocks(obs)[b])) < GOAL_TOLERANCE
        return 3 if near and not placed else 2

    def progress(self, t: Transition) -> bool:
        """The reference's per-stage progress test, on the oracle's current block and target
        (a distance that did not decrease is no progress)."""
        before, after = np.asarray(t.obs), np.asarray(t.next_obs)
        b, tt, phase = self._plan(t)
        stage = self.stage(t)
        effector = (before[6:8], after[6:8])
        block = (blocks(before)[b], blocks(after)[b])
        if stage in (0, 2):
            goals = (blocks(before)[b], blocks(after)[b])
            name = PHASES[phase]
            if stage == 2 and name in ("return_to_first_preblock", "return_to_origin"):
                waypoints = np.asarray(t.info["expert_waypoints"])
                point = waypoints[0:2] if name == "return_to_first_preblock" else waypoints[2:4]
                goals = (point, point)
            return _closer(effector, *goals)
        return _closer(block, targets(before)[tt], targets(after)[tt])

    def optimal(self, t: Transition) -> bool:
        """The effector closed in on the expert's target at s_t (as Sweep and BoxClose: nearer
        than before by more than 1 mm, or within ``reach_tolerance``), or progress on a step
        that ends within :data:`ON_PLAN` of that target."""
        target = np.asarray(t.expert_action, dtype=np.float64)
        after = float(np.linalg.norm(target - t.next_obs[6:8]))
        before = float(np.linalg.norm(target - t.obs[6:8]))
        towards = after < before - PROGRESS_MARGIN or after < self.reach_tolerance
        return towards or (after < ON_PLAN and self.progress(t))

    def guidance(self, t: Transition) -> list[Guidance]:
        expert = np.asarray(t.expert_action, dtype=np.float64)
        items: list[Guidance] = []
        for i, slot in enumerate(BLOCKPUSH_AXES):
            residual = float(expert[i] - t.next_obs[6 + i])
            if abs(residual) >= self.axis_dead_band:
                items.append(Guidance(slot.name, 1 if residual >= 0 else 2, abs(residual)))
        return items


def order_shares(episodes: Sequence[Any]) -> dict[str, float]:
    """Dataset card rows: the share of episodes whose oracle drew each (block, target) order
    (its first pair, reported at reset)."""
    names = ("block", "block2"), ("target", "target2")
    counts = dict.fromkeys(ORDERS, 0)
    for episode in episodes:
        block, target, _ = (int(v) for v in episode.infos["expert_plan"][0])
        counts[next(o for o in ORDERS if o[:2] == (block, target))] += 1
    n = max(1, len(episodes))
    return {
        f"episodes with order {names[0][o[0]]} → {names[1][o[1]]}, {names[0][o[2]]} → "
        f"{names[1][o[3]]}": count / n
        for o, count in counts.items()
    }


def effector_step(obs: np.ndarray, action: np.ndarray) -> np.ndarray:
    """Critic features (..., 2): the commanded xy target − the measured effector.

    Slicing and arithmetic only: NumPy arrays or torch tensors (differentiable).
    """
    return action[..., :2] - obs[..., 6:8]


BLOCKPUSH = register_task(
    Task(
        name="blockpush",
        title="BlockPush",
        description=(
            "BlockPushMultimodal (IBC / diffusion_policy) in PyBullet: an xArm6 pushes two "
            "blocks into two targets in either order. 16-D observation (blocks' and targets' "
            "xy + yaw, effector and effector-target xy), 2-D action (absolute effector xy "
            "target, executed for up to 20 control steps at 10 Hz), horizon 350."
        ),
        make_base_env=BlockPushTaskEnv,
        make_expert=BlockPushExpert,
        make_labeler=BlockPushLabeler,
        schema=BLOCKPUSH_SCHEMA,
        horizon=350,
        observation_names=OBSERVATION_NAMES,
        action_names=("target_x", "target_y"),
        action_low=WORKSPACE_LOW,
        action_high=WORKSPACE_HIGH,
        expert_success_threshold=0.9,
        requirements=("pybullet>=3.2",),
        critic_features=effector_step,
        card_statistics=order_shares,
        # v1: <A> progress needs a 1 mm margin (v0 had none). v2: the oracle's phases end on
        # the measured effector (noisy executions progress), <T> never "push" while the
        # oracle retreats, <A> progress only within ON_PLAN of the oracle's target.
        dataset_version=2,
        episodes_version=2,  # the oracle's phases changed, so its episodes did
    )
)
