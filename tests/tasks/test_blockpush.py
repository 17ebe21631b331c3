"""BlockPush physics, oracle and label rules (label-rules.md §5 with the listed fixes)."""

import math

import numpy as np
import pytest

from lcgym.core.task import Transition

pytest.importorskip("pybullet")

from lcgym.tasks.blockpush import (
    BLOCK_HALF,
    ORDERS,
    PHASES,
    BlockPushExpert,
    BlockPushLabeler,
    BlockPushTaskEnv,
    between_modes,
    blocks_in_targets,
    first_push,
    fold_yaw,
    occupied_targets,
    order_shares,
    order_steps,
    pre_block_points,
    undecided,
)


@pytest.fixture(scope="module")
def env():
    env = BlockPushTaskEnv()
    yield env
    env.close()


def block_z(env, k=0):
    return env.scene.p.getBasePositionAndOrientation(env.scene.blocks[k])[0][2]


def test_a_block_pushed_straight_moves_straight_without_tunnelling_or_spinning(env):
    env.reset(seed=0)
    scene = env.scene
    scene.place(scene.blocks[1], np.array([0.2, 0.4]), 0.0, BLOCK_HALF)
    scene.place(scene.blocks[0], np.array([0.6, 0.4]), 0.0, BLOCK_HALF)
    for y in np.linspace(-0.4, -0.27, 8):  # go behind the block's start, away from it
        env.step(np.array([0.45, y]))
    scene.place(scene.blocks[0], np.array([0.45, -0.2]), 0.0, BLOCK_HALF - 0.001)
    start = env.observation()
    heights, gaps = [], []
    for y in np.arange(-0.26, -0.095, 0.01):  # a 12 cm push (a point pusher drifts beyond)
        obs, *_ = env.step(np.array([0.45, y]))
        heights.append(block_z(env))
        gaps.append(obs[1] - obs[7])  # block y − effector y
    moved = obs[0:2] - start[0:2]
    assert moved[1] > 0.1  # pushed along +y ...
    assert abs(moved[0]) < 0.003  # ... straight
    assert abs(float(fold_yaw(obs[2] - start[2]))) < 0.1  # without spinning (< 6°)
    assert max(abs(h - (BLOCK_HALF - 0.001)) for h in heights) < 0.003  # on the table
    assert min(gaps) > BLOCK_HALF  # the pusher never passes into the block


def test_reset_is_seeded_and_follows_the_layout(env):
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3)
    np.testing.assert_array_equal(a, b)
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert abs(obs[0] - obs[3]) > 0.1  # blocks apart along x
        assert all(-0.36 < obs[k] < -0.04 for k in (1, 4))  # blocks at y = -0.2 ± 0.15
        assert sorted([round(obs[10], 1), round(obs[13], 1)]) == [0.3, 0.5]  # targets side by side
        assert all(abs(obs[k]) <= math.pi / 4 for k in (2, 5, 12, 15))  # folded yaws
        assert all(abs(obs[k]) < math.pi / 30 + 1e-6 for k in (12, 15))
        np.testing.assert_allclose(obs[8:10], [0.3, -0.4])
        assert info == {"success": False, "blocks_in_targets": 0}


def test_yaw_is_folded_by_the_squares_symmetry():
    assert fold_yaw(math.pi) == pytest.approx(0.0)
    assert fold_yaw(math.pi / 2 + 0.1) == pytest.approx(0.1)
    assert fold_yaw(-math.pi / 4 - 0.01) == pytest.approx(math.pi / 4 - 0.01)


def obs_with(block=(0.3, -0.2), block2=(0.5, -0.2), effector=(0.3, -0.4), target=(0.28, 0.2),
             target2=(0.52, 0.2)):  # fmt: skip
    return np.array(
        [*block, 0, *block2, 0, *effector, *effector, *target, 0, *target2, 0], dtype=np.float64
    )


def test_success_needs_each_block_in_a_different_target():
    assert blocks_in_targets(obs_with(block=(0.28, 0.2), block2=(0.52, 0.23))) == 2
    assert blocks_in_targets(obs_with(block=(0.52, 0.2), block2=(0.28, 0.19))) == 2  # crossed
    assert blocks_in_targets(obs_with(block=(0.28, 0.2), block2=(0.29, 0.21))) == 1  # same one
    assert blocks_in_targets(obs_with(block=(0.28, 0.26))) == 0  # 6 cm off
    assert occupied_targets(obs_with(block=(0.28, 0.2), block2=(0.29, 0.21))) == 1


def transition(obs, next_obs, plan=(0, 0, 0), expert=None, next_expert=None, waypoints=None):
    expert = np.asarray(expert if expert is not None else obs[8:10], dtype=np.float32)
    return Transition(
        obs=obs,
        action=next_obs[6:8],
        next_obs=next_obs,
        expert_action=expert,
        next_expert_action=np.asarray(
            next_expert if next_expert is not None else expert, dtype=np.float32
        ),
        info={
            "expert_plan": np.array(plan, dtype=np.float64),
            "expert_waypoints": np.zeros(4) if waypoints is None else np.asarray(waypoints),
        },
    )


def test_stages_follow_occupied_targets_and_the_current_block():
    labeler = BlockPushLabeler()
    far, near = obs_with(), obs_with(effector=(0.3, -0.25))
    assert labeler.stage(transition(far, far)) == 0
    assert labeler.stage(transition(far, near)) == 1
    one_in = obs_with(block=(0.28, 0.2), effector=(0.3, 0.0))
    assert labeler.stage(transition(one_in, one_in, plan=(1, 1, 1))) == 2  # retreating
    pushing = obs_with(block=(0.28, 0.2), effector=(0.5, -0.25))
    assert labeler.stage(transition(pushing, pushing, plan=(1, 1, 4))) == 3
    both = obs_with(block=(0.28, 0.2), block2=(0.52, 0.2))
    assert labeler.stage(transition(both, both, plan=(1, 1, 4))) == 3  # the reference froze it


def test_standing_still_is_bad_and_progress_or_following_the_expert_is_good():
    labeler = BlockPushLabeler()
    start = obs_with()
    assert not labeler.optimal(transition(start, start, expert=(0.3, -0.35)))
    toward_block = obs_with(effector=(0.3, -0.37))
    assert labeler.optimal(transition(start, toward_block, expert=(0.2, 0.5)))
    # away from the current block (block 0) but onto the expert's own target: good
    sideways = obs_with(effector=(0.33, -0.4))
    assert labeler.optimal(transition(start, sideways, expert=(0.33, -0.4)))
    assert not labeler.optimal(transition(start, sideways, expert=(0.25, -0.4)))
    # pushing: the current block must near the current target
    before = obs_with(effector=(0.3, -0.25))
    pushed = obs_with(block=(0.3, -0.18), effector=(0.3, -0.23))
    assert labeler.optimal(transition(before, pushed, expert=(0.5, 0.5)))
    off = obs_with(block=(0.3, -0.22), effector=(0.3, -0.23))  # the block moved away
    assert not labeler.optimal(transition(before, off, plan=(0, 0, 4), expert=(0.3, -0.3)))


def test_jitter_under_a_millimetre_is_not_progress():
    labeler = BlockPushLabeler()
    start = obs_with()  # effector at (0.3, -0.4)
    # micrometres toward the block and toward the expert's (distant) target: v0 said good
    jitter = obs_with(effector=(0.3, -0.4 + 0.0005))
    assert not labeler.optimal(transition(start, jitter, expert=(0.3, 0.5)))
    step = obs_with(effector=(0.3, -0.4 + 0.0015))
    assert labeler.optimal(transition(start, step, expert=(0.3, 0.5)))


def test_retreat_phases_are_judged_against_the_oracles_waypoints():
    labeler = BlockPushLabeler()
    one_in = obs_with(block=(0.28, 0.2), effector=(0.3, 0.05))
    back = obs_with(block=(0.28, 0.2), effector=(0.3, 0.0))
    waypoints = (0.3, 0.1, 0.3, -0.4)  # first pre-block point, start point
    phase = PHASES.index("return_to_first_preblock")
    beside = (0.32, 0.025)  # as far from the step's end as from its start, within ON_PLAN
    assert not labeler.optimal(transition(one_in, back, (1, 1, phase), beside, beside, waypoints))
    phase = PHASES.index("return_to_origin")
    assert labeler.optimal(transition(one_in, back, (1, 1, phase), beside, beside, waypoints))


def test_axes_point_back_to_the_experts_target_beyond_the_controllers_tolerance():
    labeler = BlockPushLabeler()
    before, after = obs_with(effector=(0.3, -0.4)), obs_with(effector=(0.29, -0.45))
    items = labeler.guidance(transition(before, after, expert=(0.35, -0.3)))
    assert {(g.slot, g.value) for g in items} == {("x", 1), ("y", 1)}  # +x "left", +y "front"
    items = labeler.guidance(transition(before, after, expert=(0.295, -0.3)))
    assert [(g.slot, g.value) for g in items] == [("y", 1)]  # 5 mm off in x: within tolerance
    assert labeler.guidance(transition(before, after, expert=(0.29, -0.45))) == []


def test_the_oracle_succeeds_in_every_order(env):
    expert, seen, successes = BlockPushExpert(), set(), []
    for seed in range(12):
        env.reset(seed=seed)
        expert.reset(env, seed)
        seen.add(expert.order)
        for _ in range(350):
            _, _, done, _, info = env.step(expert(env))
            if done:
                break
        successes.append(info["success"])
    assert set(ORDERS) == seen and np.mean(successes) >= 0.9


def test_the_card_counts_each_order_from_the_plan_at_reset():
    class Episode:
        def __init__(self, block, target):
            self.infos = {"expert_plan": np.array([[block, target, 0], [1 - block, 0, 4]])}

    shares = order_shares([Episode(0, 1), Episode(0, 1), Episode(1, 1), Episode(0, 0)])
    assert shares == {
        "episodes with order block → target, block2 → target2": 0.25,
        "episodes with order block → target2, block2 → target": 0.5,
        "episodes with order block2 → target, block → target2": 0.0,
        "episodes with order block2 → target2, block → target": 0.25,
    }


def test_a_noisy_oracle_reaches_its_phases_from_the_measured_effector(env):
    # v1's oracle waited for its commanded target to be within 1 mm of the pre-block point,
    # which noise moves: every noisy episode stayed in "move_to_pre_block"
    expert, rng, half_range = BlockPushExpert(), np.random.default_rng(0), (env.high - env.low) / 2
    env.reset(seed=1)
    expert.reset(env, 1)
    seen = set()
    for _ in range(30):
        env.step(expert(env) + rng.normal(0, 0.05, 2) * half_range)
        seen.add(PHASES[expert.phase])
    assert seen - {"move_to_pre_block"}  # it reached the pre-block point and went on


def test_retreating_past_the_second_block_is_not_pushing_it():
    labeler = BlockPushLabeler()
    one_in = obs_with(block=(0.28, 0.2), block2=(0.5, -0.3), effector=(0.5, -0.33))
    for phase in ("return_to_first_preblock", "return_to_origin"):
        plan = (1, 1, PHASES.index(phase))
        assert labeler.stage(transition(one_in, one_in, plan=plan)) == 2
    plan = (1, 1, PHASES.index("move_to_pre_block"))
    assert labeler.stage(transition(one_in, one_in, plan=plan)) == 3


@pytest.mark.parametrize("index", [5, 20])  # held-out seeds that regressed with v1's <T>
def test_oracle_episodes_never_go_back_a_stage(index):
    from lcgym.data.collection import EVAL_SEED_OFFSET
    from tests.tasks.rollouts import expert_episode

    codes, success = expert_episode("lcgym/BlockPush-v0", EVAL_SEED_OFFSET + index)
    assert success and list(codes[:, 0]) == sorted(codes[:, 0])


def test_progress_off_the_oracles_plan_is_bad():
    labeler = BlockPushLabeler()
    start = obs_with(effector=(0.6, -0.45))  # the current block 0 is at (0.3, -0.2)
    # a random jump across the workspace that ends nearer the block than it started (v1: good)
    jump = obs_with(effector=(0.3, 0.1))
    assert not labeler.optimal(transition(start, jump, expert=(0.58, -0.43)))
    # the same progress from a step that stays within one oracle step of its target: good
    close = obs_with(effector=(0.56, -0.43))
    assert labeler.optimal(transition(start, close, expert=(0.58, -0.41)))
    # a push that moves the block to its target off the plan (the pusher 5 cm away): bad
    before = obs_with(effector=(0.3, -0.25))
    pushed = obs_with(block=(0.3, -0.17), effector=(0.35, -0.22))
    assert not labeler.optimal(transition(before, pushed, expert=(0.3, -0.2)))
    assert labeler.optimal(transition(before, pushed, expert=(0.33, -0.2)))


def layout(ee=(0.3, -0.4)):
    """A 16-D observation: blocks at (0.4, -0.2) and (0.55, -0.1), targets at (0.4, 0.2) and
    (0.55, 0.25), the effector (and its commanded target) at ``ee``."""
    obs = np.zeros(16)
    obs[0:2], obs[3:5], obs[10:12], obs[13:15] = (0.4, -0.2), (0.55, -0.1), (0.4, 0.2), (0.55, 0.25)
    obs[6:8] = obs[8:10] = ee
    return obs


def test_the_first_push_is_the_first_block_to_move_more_than_a_centimetre():
    still = np.stack([layout()] * 5)
    assert first_push(still) == (-1, 5)
    moving = still.copy()
    moving[3:, 3] += 0.015  # block 2 moves at observation 3
    moving[4:, 0] += 0.005  # block 1 moves, but less than a centimetre
    assert first_push(moving) == (1, 3)
    both = still.copy()
    both[2:, 0], both[2:, 4] = both[2:, 0] + 0.03, both[2:, 4] + 0.02
    assert first_push(both) == (0, 2)  # the farther of the two


def test_a_state_is_undecided_until_the_effector_nears_a_pre_block_point():
    obs = layout()
    points = pre_block_points(obs)
    # block 1 toward target 1 is straight up +y: its pre-block point is 5 cm below the block
    np.testing.assert_allclose(points[0], (0.4, -0.25))
    assert undecided(obs)
    assert not undecided(layout(ee=points[2] + (0.0, 0.03)))


def test_between_modes_is_nearer_the_mean_than_any_mode():
    modes = np.array([[0.03, 0.0], [-0.03, 0.0]])
    assert between_modes(np.zeros(2), modes) == (0.03, True)
    assert between_modes(np.array([0.03, 0.0]), modes) == (0.0, False)


def test_the_oracles_first_step_is_the_order_step_of_its_order(env):
    """Each order's step from a fresh plan is what the oracle of that order does first."""
    expert, checked = BlockPushExpert(), 0
    for seed in range(8):
        env.reset(seed=seed)
        expert.reset(env, seed)
        obs = env.observation()
        if not undecided(obs):  # a pre-block point within 5 cm of the start
            continue
        step = expert(env) - obs[8:10]
        modes = order_steps(obs)
        np.testing.assert_allclose(modes[ORDERS.index(expert.order)], step, atol=1e-6)
        assert between_modes(step, modes)[1] is False
        checked += 1
    assert checked >= 4
