"""Maze label rules (label-rules.md §2, re-derived for the y-up frame) and expert."""

import math

import numpy as np
import pytest

import lcgym  # noqa: F401
from lcgym.core.task import Transition
from lcgym.core.templates import NEGATIVE, POSITIVE
from lcgym.tasks.maze import (
    DIRECTIONS,
    MazeLabeler,
    bfs_path,
    compass_direction,
    movement_flags,
    within_angle,
)

pytest.importorskip("gymnasium_robotics")


def rotate(v, degrees):
    a = math.radians(degrees)
    return np.array(
        [v[0] * math.cos(a) - v[1] * math.sin(a), v[0] * math.sin(a) + v[1] * math.cos(a)]
    )


@pytest.mark.parametrize(
    ("offset", "word"),
    [
        ((1, 0), "east"),
        ((1, 1), "northeast"),
        ((0, 1), "north"),
        ((-1, 1), "northwest"),
        ((-1, 0), "west"),
        ((-1, -1), "southwest"),
        ((0, -1), "south"),
        ((1, -1), "southeast"),
    ],
)
def test_compass_words_in_the_y_up_frame(offset, word):
    position = np.array([0.3, -1.2])
    assert DIRECTIONS[compass_direction(position, position + np.array(offset))] == word


def test_action_optimality_by_angle_not_magnitude():
    expert, threshold = np.array([1.0, 0.0]), MazeLabeler().angle_threshold
    assert within_angle(rotate(expert, 17) * 0.1, expert, threshold)
    assert not within_angle(rotate(expert, 19), expert, threshold)
    assert not within_angle(rotate(expert, -30) * 5, expert, threshold)
    # zero actions: no NaN; good only when the expert also rests
    assert not within_angle(np.zeros(2), expert, threshold)
    assert within_angle(np.zeros(2), np.zeros(2), threshold)
    assert not within_angle(expert, np.zeros(2), threshold)


@pytest.mark.parametrize(
    ("degrees", "flags"),
    [
        (5, {"forward"}),
        (90, {"left"}),
        (-90, {"right"}),
        (180, {"slow"}),
        (144, {"slow", "left"}),
        (-144, {"slow", "right"}),
        (160, {"slow"}),
    ],
)
def test_movement_flags_from_the_signed_angle(degrees, flags):
    velocity = np.array([0.5, 0.0])
    items = movement_flags(velocity, rotate(np.array([1.0, 0.0]), degrees))
    assert {g.slot for g in items} == flags


def test_zero_velocity_and_zero_expert():
    assert [g.slot for g in movement_flags(np.zeros(2), np.array([0.0, 1.0]))] == ["forward"]
    assert movement_flags(np.array([0.3, 0.0]), np.zeros(2)) == []


def test_label_text_and_connectives():
    labeler = MazeLabeler()
    obs0 = np.array([0.0, 0.0, 0.5, 0.0, 2.0, 0.0])
    obs1 = np.array([0.05, 0.0, 0.5, 0.0, 2.0, 0.0])
    info = {"expert_waypoint": np.array([0.0, 1.0])}
    bad = labeler.label(
        Transition(
            obs0, np.array([-1.0, 0.0]), obs1, np.array([1.0, 0.0]), np.array([0.0, 1.0]), info
        )
    )
    assert bad.stage == DIRECTIONS.index("north") and not bad.optimal
    assert [g.slot for g in bad.guidance] == ["left"]
    text = bad.with_text(np.random.default_rng(0)).text
    assert "north direction" in text and "left here" in text
    parts = [p.split(", ")[0] for p in text.split(". ")[1:]]
    assert parts[0] in NEGATIVE and parts[1] in POSITIVE
    np.testing.assert_array_equal(bad.schema.parse(text), bad.codes)
    assert len(bad.schema.heads) == 6 and max(len(h.classes) for h in bad.schema.heads) == 8


def test_bfs_path_goes_around_walls():
    grid = np.array([[1, 1, 1, 1], [1, 0, 1, 1], [1, 0, 0, 1], [1, 1, 1, 1]])
    assert bfs_path(grid, (1, 1), (2, 2)) == [(1, 1), (2, 1), (2, 2)]


def test_the_executed_clipped_action_is_labelled():
    # PointMaze clips forces to [-1, 1]: 3 × a saturated expert force executes as the expert's.
    import gymnasium as gym

    env = gym.make("lcgym/Maze-v0")
    _, info = env.reset(seed=0)
    expert = info["expert_action"]
    assert abs(expert[0]) == 1.0
    _, _, _, _, info = env.step(expert * np.array([3.0, 1.0], dtype=np.float32))
    assert info["critique_codes"][1] == 1, info["critique"]
    env.close()
