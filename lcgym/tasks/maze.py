"""Maze: gymnasium-robotics PointMaze_Medium (label-rules.md §2, the paper's Maze task).

Setting: the medium maze of D4RL maze2d-medium, terminating on success (within 0.45 of the
goal), horizon 250; 6-D observation ``[x, y, vx, vy, goal_x, goal_y]``, 2-D force action in
[-1, 1]². Start and goal cells (with position noise) are drawn on every reset from the seed.

Expert: a waypoint controller written here: breadth-first search over the maze grid from the
ball's cell to the goal's cell, waypoints at the centres of the path's cells (each but the last
jittered by −U(0, 0.2) per coordinate, drawn from a generator seeded at reset), the goal as the
final waypoint, PD tracking ``clip(10 (w − p) − 1 · v, −1, 1)``, advancing once within 0.1 of a
waypoint and replanning when the ball leaves the planned path.

Labels: <T> the compass direction of the next waypoint, re-derived for the y-up frame of
gymnasium-robotics (east = +x, north = +y); <A> bad iff the action is more than 18° from the
expert action at s_t; <M> forward / slow down / turn left / turn right from the signed angle
between the velocity and the new expert action. Deviations: a zero action is judged against
the expert (good only if the expert also rests) instead of producing NaN; at (near) zero
velocity only "forward" can fire (the reference's φ = 0 convention, now explicit).
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lcgym.core.critique import ConnectiveRule, Guidance, LabelSchema, PhraseSlot, Stage
from lcgym.core.task import Task, Transition, TransitionLabeler, register_task
from lcgym.utils import require

DIRECTIONS = ("east", "northeast", "north", "northwest", "west", "southwest", "south", "southeast")
"""Compass words for θ = 0, 45°, 90°, … in the y-up frame (counter-clockwise from +x)."""
MIN_NORM = 1e-6
MIN_SPEED = 1e-3


class MazeTaskEnv(gym.Env):
    """PointMaze_Medium with a flat 6-D observation; terminates on success.

    Args:
        render_mode: forwarded to gymnasium-robotics.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, render_mode: str | None = None) -> None:
        require("gymnasium_robotics", "lcgym[maze]")
        from gymnasium_robotics.envs.maze.maps import MEDIUM_MAZE
        from gymnasium_robotics.envs.maze.point_maze import PointMazeEnv

        self.maze_env = PointMazeEnv(
            maze_map=MEDIUM_MAZE, render_mode=render_mode, continuing_task=False
        )
        self.render_mode = render_mode
        self.grid = np.array(MEDIUM_MAZE, dtype=np.int64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(6,), dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    @property
    def maze(self) -> Any:
        return self.maze_env.maze

    @staticmethod
    def _flatten(obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.concatenate([obs["observation"], obs["desired_goal"]]).astype(np.float64)

    def observation(self) -> np.ndarray:
        """The current flat observation (what ``reset``/``step`` last returned)."""
        point, _ = self.maze_env.point_env._get_obs()
        return np.concatenate([point, self.maze_env.goal]).astype(np.float64)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        obs, info = self.maze_env.reset(seed=seed, options=options)
        return self._flatten(obs), {"success": bool(info["success"])}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(f"Maze expects an action of shape (2,), got {action.shape}")
        obs, reward, terminated, _, info = self.maze_env.step(action)
        success = bool(info["success"])
        return self._flatten(obs), float(reward), bool(terminated), False, {"success": success}

    def render(self) -> Any:
        return self.maze_env.render()

    def close(self) -> None:
        self.maze_env.close()


def bfs_path(
    grid: np.ndarray, start: tuple[int, int], goal: tuple[int, int]
) -> list[tuple[int, int]]:
    """Shortest 4-connected path of free cells from ``start`` to ``goal`` (both included)."""
    if start == goal:
        return [start]
    previous: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nxt = (cell[0] + dr, cell[1] + dc)
            if grid[nxt] == 1 or nxt in previous:
                continue
            previous[nxt] = cell
            if nxt == goal:
                path = [nxt]
                while previous[path[-1]] is not None:
                    path.append(previous[path[-1]])  # type: ignore[arg-type]
                return path[::-1]
            queue.append(nxt)
    return [start]


class MazeExpert:
    """Waypoint controller (see the module docstring).

    Args:
        kp, kd: PD gains (10, −1 as in D4RL's controller: ``kp (w − p) − kd v`` with kd = 1).
        jitter: waypoint jitter bound.
        reach: waypoint advance radius.
    """

    def __init__(self, kp: float = 10.0, kd: float = 1.0, jitter: float = 0.2, reach: float = 0.1):
        self.kp, self.kd, self.jitter, self.reach = kp, kd, jitter, reach
        self.rng = np.random.default_rng(0)
        self.cells: list[tuple[int, int]] = []
        self.waypoints: list[np.ndarray] = []
        self.index = 0
        self.current = np.zeros(2)

    def reset(self, env: gym.Env, seed: int | None) -> None:
        """Start of an episode: reseed the jitter generator and plan."""
        if seed is not None:
            self.rng = np.random.default_rng([int(seed), 0x3A2E])
        self.cells = []

    def _plan(self, env: MazeTaskEnv, position: np.ndarray, goal: np.ndarray) -> None:
        maze = env.maze
        start = tuple(int(v) for v in maze.cell_xy_to_rowcol(position))
        target = tuple(int(v) for v in maze.cell_xy_to_rowcol(goal))
        self.cells = bfs_path(env.grid, start, target)
        points = [
            np.asarray(maze.cell_rowcol_to_xy(np.array(c)), dtype=np.float64)
            for c in self.cells[1:-1]
        ]
        points = [p - self.rng.uniform(0.0, self.jitter, size=2) for p in points]
        self.waypoints = [*points, np.asarray(goal, dtype=np.float64)]
        self.index = 0

    def target(self, env: gym.Env) -> np.ndarray:
        """The current waypoint (plans or advances first)."""
        obs = env.observation()
        position, goal = obs[0:2], obs[4:6]
        cell = tuple(int(v) for v in env.maze.cell_xy_to_rowcol(position))
        if not self.cells or cell not in self.cells:
            self._plan(env, position, goal)
        while (
            self.index < len(self.waypoints) - 1
            and np.linalg.norm(self.waypoints[self.index] - position) < self.reach
        ):
            self.index += 1
        return self.waypoints[self.index]

    def __call__(self, env: gym.Env) -> np.ndarray:
        obs = env.observation()
        self.current = self.target(env)
        action = self.kp * (self.current - obs[0:2]) - self.kd * obs[2:4]
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    def label_features(self, env: gym.Env) -> dict[str, np.ndarray]:
        """The waypoint chosen by the last call (<T> of the Maze labels)."""
        return {"expert_waypoint": self.current.astype(np.float64).copy()}


def _family(*verbs: str, what: str) -> tuple[str, ...]:
    return tuple(f"you should {v} {what}." for v in verbs)


MAZE_SCHEMA = LabelSchema(
    task="maze",
    stages=tuple(
        Stage(
            direction,
            tuple(
                f"You should {verb} in the {direction} direction."
                for verb in ("move", "go", "continue", "head")
            ),
            progress=0.0,
        )
        for direction in DIRECTIONS
    ),
    slots=(
        PhraseSlot("forward", ("forward",), (_family("move", "go", "keep going", what="forward"),)),
        PhraseSlot("slow", ("slow down",), (("you should slow down.", "you should go slower."),)),
        PhraseSlot(
            "left",
            ("turn left",),
            (tuple(f"you should {v} left here." for v in ("turn", "go", "take a", "make a")),),
        ),
        PhraseSlot(
            "right",
            ("turn right",),
            (tuple(f"you should {v} right here." for v in ("turn", "go", "take a", "make a")),),
        ),
    ),
    connectives=ConnectiveRule(a_good="positive", a_bad="negative"),
)


def signed_angle(v: np.ndarray, w: np.ndarray) -> float:
    """Angle from v to w in (−π, π]; positive is counter-clockwise (a left turn, y-up)."""
    return math.atan2(v[0] * w[1] - v[1] * w[0], v[0] * w[0] + v[1] * w[1])


def compass_direction(position: np.ndarray, waypoint: np.ndarray) -> int:
    """Index into :data:`DIRECTIONS` of the waypoint seen from ``position`` (θ / 45°, rounded)."""
    theta = math.atan2(waypoint[1] - position[1], waypoint[0] - position[0]) % (2 * math.pi)
    return round(theta / (math.pi / 4)) % 8


def within_angle(action: np.ndarray, expert: np.ndarray, threshold: float) -> bool:
    """<A>: the unsigned angle between action and expert action is at most ``threshold``.

    A zero action (or zero expert action) is good only if both are zero.
    """
    a_norm, e_norm = np.linalg.norm(action), np.linalg.norm(expert)
    if a_norm < MIN_NORM or e_norm < MIN_NORM:
        return bool(a_norm < MIN_NORM and e_norm < MIN_NORM)
    return abs(signed_angle(action, expert)) <= threshold


def movement_flags(velocity: np.ndarray, next_expert: np.ndarray) -> list[Guidance]:
    """<M>: forward / slow down / turn left / turn right from the signed angle velocity → π_E."""
    if np.linalg.norm(next_expert) < MIN_NORM:
        return []
    if np.linalg.norm(velocity) < MIN_SPEED:
        return [Guidance("forward", 1)]
    phi = signed_angle(velocity, next_expert)
    items = []
    if abs(phi) < math.pi / 8:
        items.append(Guidance("forward", 1))
    if abs(phi) > 5 * math.pi / 7:
        items.append(Guidance("slow", 1))
    if math.pi / 8 < phi < 7 * math.pi / 8:
        items.append(Guidance("left", 1))
    if -7 * math.pi / 8 < phi < -math.pi / 8:
        items.append(Guidance("right", 1))
    return items


class MazeLabeler(TransitionLabeler):
    """<T> waypoint direction, <A> 18° rule, <M> flags (label-rules §2, y-up frame).

    <T> from s_{t+1} and the new waypoint, <A> against π_E(s_t), <M> against π_E(s_{t+1}).
    """

    schema = MAZE_SCHEMA

    def __init__(self, angle_threshold: float = math.pi / 10) -> None:
        self.angle_threshold = angle_threshold

    def stage(self, t: Transition) -> int:
        return compass_direction(t.next_obs[0:2], np.asarray(t.info["expert_waypoint"]))

    def optimal(self, t: Transition) -> bool:
        return within_angle(np.asarray(t.action), np.asarray(t.expert_action), self.angle_threshold)

    def guidance(self, t: Transition) -> list[Guidance]:
        return movement_flags(t.next_obs[2:4], np.asarray(t.next_expert_action))


MAZE = register_task(
    Task(
        name="maze",
        title="Maze",
        description=(
            "gymnasium-robotics PointMaze_Medium (D4RL maze2d-medium's layout): navigate the ball "
            "to the goal. 6-D observation (position, velocity, goal), 2-D force action, "
            "horizon 250, terminates within 0.45 of the goal."
        ),
        make_base_env=MazeTaskEnv,
        make_expert=MazeExpert,
        make_labeler=MazeLabeler,
        schema=MAZE_SCHEMA,
        horizon=250,
        observation_names=("x", "y", "vx", "vy", "goal_x", "goal_y"),
        action_names=("force_x", "force_y"),
        action_low=(-1.0, -1.0),
        action_high=(1.0, 1.0),
        expert_success_threshold=0.9,
        requirements=("gymnasium-robotics>=1.3", "mujoco==3.3.0"),
    )
)
