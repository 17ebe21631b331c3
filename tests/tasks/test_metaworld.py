"""Label-rule unit tests (label-rules.md §4) on hand-computed transitions, and the experts."""

import gymnasium as gym
import numpy as np
import pytest

import lcgym  # noqa: F401
from lcgym.core.task import Transition, get_task
from lcgym.core.templates import NEGATIVE, POSITIVE
from lcgym.data import load_recipe
from lcgym.tasks.metaworld import BoxCloseLabeler, SweepLabeler
from tests.tasks.rollouts import random_action_codes

GOAL = [0.5, 0.6, 0.0]


def obs(hand, obj=(0.0, 0.6, 0.02), goal=GOAL):
    return np.array([*hand, *obj, *goal], dtype=np.float64)


def label(
    labeler, hand0, hand1, expert, grab=0.0, obj0=(0.0, 0.6, 0.02), obj1=None, next_expert=None
):
    """Label a hand move; π_E(s_{t+1}) defaults to π_E(s_t) (the same waypoint)."""
    s0, s1 = obs(hand0, obj0), obs(hand1, obj0 if obj1 is None else obj1)
    expert = np.array(expert, dtype=np.float64)
    following = expert if next_expert is None else np.array(next_expert, dtype=np.float64)
    return labeler.label(Transition(s0, np.array([*hand1, grab]), s1, expert, following, {}))


@pytest.fixture
def sweep():
    labeler = SweepLabeler()
    labeler.reset(obs((0.0, 0.6, 0.2)), {})
    return labeler


def codes(critique):
    return dict(zip([h.name for h in critique.schema.heads], critique.codes.tolist(), strict=True))


def test_action_good_iff_distance_to_expert_target_did_not_grow(sweep):
    expert = [0.1, 0.6, 0.2, -1.0]
    assert label(sweep, (0, 0.6, 0.2), (0.05, 0.6, 0.2), expert).optimal
    assert not label(sweep, (0, 0.6, 0.2), (-0.05, 0.6, 0.2), expert).optimal


def test_the_kinematic_oracle_is_the_a_rule_with_the_hand_at_the_commanded_target(sweep):
    import torch

    from lcgym.tasks.metaworld import KINEMATIC_ORACLE

    rng = np.random.default_rng(0)
    hand0 = rng.uniform(-0.1, 0.1, (64, 3)) + np.array([0.0, 0.6, 0.2])
    expert = np.concatenate([hand0 + rng.normal(0, 0.05, (64, 3)), np.zeros((64, 1))], 1)
    action = np.concatenate([expert[:, :3] + rng.normal(0, 0.05, (64, 3)), np.zeros((64, 1))], 1)
    action[:8, :3] = expert[:8, :3] + 0.004  # within the reach tolerance: never worse
    states = np.stack([obs(h) for h in hand0])
    worse = KINEMATIC_ORACLE.worse(*(torch.as_tensor(x) for x in (states, expert, action)))
    rows = zip(hand0, action, expert, strict=True)
    assert worse.tolist() == [not label(sweep, h, a[:3], e).optimal for h, a, e in rows]
    assert not worse[:8].any() and worse.any()
    assert get_task("boxclose").action_oracle is KINEMATIC_ORACLE
    assert get_task("sweep").action_oracle is KINEMATIC_ORACLE


def test_ending_within_reach_tolerance_is_good(sweep):
    expert = [0.1, 0.6, 0.2, -1.0]
    assert label(sweep, (0.1, 0.6, 0.2), (0.104, 0.6, 0.2), expert).optimal
    assert not label(sweep, (0.1, 0.6, 0.2), (0.115, 0.6, 0.2), expert).optimal


@pytest.mark.parametrize(
    ("hand0", "hand1", "expert_xyz", "slot", "value", "magnitude"),
    [
        # x: residual >= 0 is "left" (class 1): e_x - p1_x = 0.1 - (-0.05) = 0.15
        ((0.0, 0.6, 0.2), (-0.05, 0.6, 0.2), (0.1, 0.6, 0.2), "x", 1, 0.15),
        # x: residual < 0 is "right" (class 2)
        ((0.0, 0.6, 0.2), (0.05, 0.6, 0.2), (-0.1, 0.6, 0.2), "x", 2, 0.15),
        # y: residual < 0 is "back" (class 2): e_y - p1_y = 0.6 - 0.65
        ((0.0, 0.61, 0.2), (0.0, 0.65, 0.2), (0.0, 0.6, 0.2), "y", 2, 0.05),
        # z: residual >= 0 is "upward" (class 1): 0.2 - 0.185 = 0.015
        ((0.0, 0.6, 0.19), (0.0, 0.6, 0.185), (0.0, 0.6, 0.2), "z", 1, 0.015),
    ],
)
def test_axis_direction_sign_per_axis(sweep, hand0, hand1, expert_xyz, slot, value, magnitude):
    critique = label(sweep, hand0, hand1, [*expert_xyz, -1.0])
    [item] = [g for g in critique.guidance if g.slot == slot]
    assert item.value == value
    assert item.magnitude == pytest.approx(magnitude)
    assert codes(critique)[slot] == value


def test_axis_included_by_distance_not_by_coordinate_decrease(sweep):
    # The hand's x decreased (the reference's buggy trigger) but it got closer to e_x: no x.
    critique = label(sweep, (0.0, 0.6, 0.2), (-0.1, 0.6, 0.2), [-0.2, 0.6, 0.2, -1.0])
    assert critique.guidance == ()
    # Error growth below the 1 mm dead-band is not mentioned either.
    critique = label(sweep, (0.2, 0.6, 0.2), (0.2005, 0.6, 0.2), [0.2, 0.6, 0.2, -1.0])
    assert critique.guidance == ()


@pytest.mark.parametrize(
    ("expert_grab", "grab", "clause"),
    [(1.0, 0.0, 2), (0.7, 0.49, 2), (-1.0, 0.7, 1), (0.5, 0.0, 0), (1.0, 0.5, 0), (0.7, 0.9, 0)],
)
def test_gripper_clause(sweep, expert_grab, grab, clause):
    critique = label(sweep, (0, 0.6, 0.2), (0, 0.6, 0.2), [0.0, 0.6, 0.2, expert_grab], grab=grab)
    assert codes(critique)["gripper"] == clause


def test_degree_words_follow_the_residual_bucket(sweep):
    rng = np.random.default_rng(0)
    for hand1_x, words in [
        (-0.005, ("slowly", "softly", "gently")),
        (-0.02, ("steadily", "calmly", "gradually")),
        (-0.2, ("firmly", "quickly", "strongly")),
    ]:
        critique = label(sweep, (0.0, 0.6, 0.2), (hand1_x, 0.6, 0.2), [0.0, 0.6, 0.2, -1.0])
        text = critique.with_text(rng).text
        assert "left" in text
        assert any(word in text for word in words), text


def test_sweep_stage_needs_moved_cube_near_hand_and_grab(sweep):
    cube0, cube1 = (0.0, 0.6, 0.0), (0.05, 0.6, 0.0)
    args = ((0.0, 0.6, 0.05), (0.05, 0.6, 0.05), [0.5, 0.6, 0.1, 0.7])
    assert label(sweep, *args, grab=0.7, obj0=cube0, obj1=cube1).stage == 1
    assert label(sweep, *args, grab=0.4, obj0=cube0, obj1=cube1).stage == 0
    assert label(sweep, *args, grab=0.7, obj0=cube0, obj1=cube0).stage == 0
    far = label(
        sweep,
        (0.0, 0.6, 0.3),
        (0.05, 0.6, 0.3),
        [0.5, 0.6, 0.1, 0.7],
        grab=0.7,
        obj0=cube0,
        obj1=cube1,
    )
    assert far.stage == 0


def test_guidance_follows_the_experts_next_move_action_its_current_target(sweep):
    # The hand reached the expert's waypoint (good <A>); the expert's next waypoint is 10 cm
    # to the right (−x) and 5 cm up, and the step overshot it by moving left: <M> points right,
    # to where the expert goes next, not back to the old waypoint.
    critique = label(
        sweep,
        (0.0, 0.6, 0.2),
        (0.1, 0.6, 0.2),
        [0.1, 0.6, 0.2, -1.0],
        next_expert=[0.0, 0.6, 0.25, 1.0],
    )
    assert critique.optimal
    assert codes(critique)["x"] == 2 and codes(critique)["gripper"] == 2  # right, close
    assert codes(critique)["z"] == 0  # the step did not move away from the next z target
    assert label(sweep, (0.0, 0.6, 0.2), (0.1, 0.6, 0.2), [0.1, 0.6, 0.2, -1.0]).guidance == ()


def test_sweep_stays_on_sweep_when_the_released_cube_slides_on(sweep):
    # The cube was swept 0.45 from its reset position (0, 0.6, 0.02); the expert released it
    # (grab −1) past x = 0.4 and it slid on, 0.11 from the hand: still "sweep".
    released = label(
        sweep,
        (0.48, 0.6, 0.11),
        (0.49, 0.6, 0.11),
        [0.5, 0.6, 0.1, -1.0],
        grab=-1.0,
        obj0=(0.45, 0.6, 0.05),
        obj1=(0.48, 0.6, 0.0),
    )
    assert released.stage == 1
    # A cube that has not left its reset position is still only "sweep" when gripped.
    nudged = label(
        sweep,
        (0.0, 0.6, 0.05),
        (0.0, 0.6, 0.05),
        [0.5, 0.6, 0.1, 0.7],
        grab=-1.0,
        obj0=(0.0, 0.6, 0.02),
        obj1=(0.01, 0.6, 0.02),
    )
    assert nudged.stage == 0


@pytest.mark.parametrize("env_id", ["lcgym/Sweep-v0", "lcgym/BoxClose-v0"])
def test_stage_never_regresses_along_successful_expert_episodes(env_id):
    env = gym.make(env_id)
    last = len(env.get_wrapper_attr("task").schema.stages) - 1
    for seed in range(10_000, 10_010):
        _, info = env.reset(seed=seed)
        stages, done = [], False
        while not done:
            _, _, terminated, truncated, info = env.step(info["expert_action"])
            stages.append(int(info["critique_codes"][0]))
            done = terminated or truncated
        assert info["success"]
        assert stages == sorted(stages) and stages[-1] == last, (seed, stages)
    env.close()


def test_boxclose_holding_the_lid_with_grab_05_is_gripped():
    # MetaWorld's box-close policy holds the lid with exactly 0.5 while it is off-centre.
    labeler = BoxCloseLabeler()
    lid = (0.0, 0.5, 0.01)
    labeler.reset(obs((0, 0.6, 0.2), lid), {})
    held = label(
        labeler,
        (0, 0.5, 0.12),
        (0, 0.52, 0.15),
        [0, 0.55, 0.15, 0.5],
        grab=0.5,
        obj0=(0.0, 0.5, 0.08),
        obj1=(0.0, 0.52, 0.11),
    )
    assert held.stage == 2


def test_boxclose_stages_and_lid_captured_at_each_reset():
    labeler = BoxCloseLabeler()
    lid_a, lid_b = (0.0, 0.5, 0.01), (0.04, 0.52, 0.01)
    labeler.reset(obs((0, 0.6, 0.2), lid_a), {})
    lifted = label(
        labeler,
        (0, 0.5, 0.1),
        (0, 0.5, 0.14),
        [0, 0.5, 0.15, 1.0],
        grab=1.0,
        obj0=lid_a,
        obj1=(0.0, 0.5, 0.07),
    )
    assert lifted.stage == 2
    held_low = label(
        labeler,
        (0, 0.5, 0.05),
        (0, 0.5, 0.08),
        [0, 0.5, 0.15, 1.0],
        grab=1.0,
        obj0=lid_a,
        obj1=(0.0, 0.5, 0.03),
    )
    assert held_low.stage == 1
    # 0.5 (the expert's command on its way to the lid) on a lid still on the table: no grip
    open_gripper = label(
        labeler,
        (0, 0.5, 0.05),
        (0, 0.5, 0.08),
        [0, 0.5, 0.15, 1.0],
        grab=0.5,
        obj0=lid_a,
        obj1=(0.0, 0.5, 0.03),
    )
    assert open_gripper.stage == 0
    # A new episode: the lid rests at lid_b. Against a stale lid_a it would count as moved.
    labeler.reset(obs((0, 0.6, 0.2), lid_b), {})
    resting = label(
        labeler,
        (0.04, 0.52, 0.05),
        (0.04, 0.52, 0.05),
        [0.04, 0.52, 0.03, 1.0],
        grab=1.0,
        obj0=lid_b,
        obj1=lid_b,
    )
    assert resting.stage == 0


def _connectives(text):
    return [part.split(", ")[0] for part in text.split(". ")[1:]]


def test_metaworld_connective_pools(sweep):
    rng = np.random.default_rng(1)
    # Good with gripper + axis: A positive, first extra (gripper) negative, then positive.
    good = label(sweep, (0.0, 0.6, 0.2), (0.0, 0.6, 0.205), [0.0, 0.6, 0.2, 1.0], grab=0.0)
    good = good.with_text(rng)
    assert good.optimal and [g.slot for g in good.guidance] == ["gripper", "z"]
    a, gripper, axis = _connectives(good.text)
    assert a in POSITIVE and gripper in NEGATIVE and axis in POSITIVE
    assert "close the gripper" in good.text or "gripper should be closed" in good.text
    # Bad: A negative, every extra positive.
    bad = label(sweep, (0.0, 0.6, 0.2), (-0.1, 0.7, 0.2), [0.1, 0.6, 0.2, 1.0], grab=0.0)
    bad = bad.with_text(rng)
    a, *extras = _connectives(bad.text)
    assert not bad.optimal and a in NEGATIVE and len(extras) == 3
    assert all(c in POSITIVE for c in extras)


@pytest.mark.parametrize("task", ["sweep", "boxclose"])
def test_dimensions_match_the_paper(task):
    spec = get_task(task)
    assert (spec.obs_dim, spec.act_dim, spec.horizon) == (9, 4, 30)


@pytest.mark.parametrize(("task", "general_steps"), [("boxclose", 76_031), ("sweep", 73_485)])
def test_packaged_recipes_target_the_papers_sizes(task, general_steps):
    recipe = load_recipe(task)
    assert recipe.expert_episodes == 500
    assert {b.kind for b in recipe.behaviours} == {"expert", "noisy", "epsilon", "random"}
    # The mixture budget plus ~7 expert steps per episode lands within 2% of the paper's D_G.
    estimate = sum(e.steps for e in recipe.mixture) + 7 * recipe.expert_episodes
    assert abs(estimate - general_steps) / general_steps < 0.02


@pytest.mark.parametrize("env_id", ["lcgym/Sweep-v0", "lcgym/BoxClose-v0"])
def test_random_actions_nearly_always_get_guidance(env_id):
    # The reference <A> rule passes about half of the random steps (47% BoxClose, 42% Sweep
    # over 100 episodes; the shared suite checks < 50%); nearly all carry corrective guidance.
    codes = random_action_codes(env_id, 200)
    assert np.mean(np.any(codes[:, 2:] > 0, axis=1)) > 0.8


@pytest.mark.parametrize("name", ["sweep", "boxclose"])
def test_strict_rule_is_the_last_label_rule_and_departs_in_writing(name):
    task = get_task(name)
    assert task.rule_names == ("paper", "strict")
    strict = task.labeler("strict")
    assert type(strict) is type(task.labeler()) and strict.strict and not task.labeler().strict
    assert "random" in task.label_rules[0].departure


def test_strict_rule_needs_the_commanded_target_near_the_experts():
    paper, strict = SweepLabeler(), SweepLabeler(strict=True)
    for labeler in (paper, strict):
        labeler.reset(obs((0.0, 0.6, 0.2)), {})
    expert, hand0, hand1 = [0.2, 0.6, 0.2, -1.0], (0.0, 0.6, 0.2), (0.05, 0.6, 0.2)

    def judged(labeler, target, grab=-1.0):
        s0, s1 = obs(hand0), obs(hand1)
        action = np.array([*target, grab], dtype=np.float64)
        e = np.array(expert, dtype=np.float64)
        return labeler.label(Transition(s0, action, s1, e, e, {})).optimal

    # 0.2 m to go: a target 0.09 m from the expert's is within half of it, 0.15 m is not
    assert judged(paper, (0.2, 0.69, 0.2)) and judged(strict, (0.2, 0.69, 0.2))
    assert judged(paper, (0.2, 0.75, 0.2)) and not judged(strict, (0.2, 0.75, 0.2))
    # the grab on the wrong side of 0.5 is bad only under the strict rule
    assert judged(paper, (0.2, 0.6, 0.2), grab=0.9)
    assert not judged(strict, (0.2, 0.6, 0.2), grab=0.9)
    # progress is still required: the hand moving away is bad under both
    s0, s1 = obs(hand0), obs((-0.05, 0.6, 0.2))
    e = np.array(expert, dtype=np.float64)
    back = Transition(s0, e, s1, e, e, {})
    assert not paper.label(back).optimal and not strict.label(back).optimal


@pytest.mark.parametrize("env_id", ["lcgym/Sweep-v0", "lcgym/BoxClose-v0"])
def test_expert_action_is_inside_the_action_box_and_good_under_both_rules(env_id):
    env = gym.make(env_id)
    task = env.get_wrapper_attr("task")
    space, strict = task.action_space, task.labeler("strict")
    for seed in range(10_000, 10_003):
        obs0, info = env.reset(seed=seed)
        strict.reset(obs0, info)
        done = False
        while not done:
            action = info["expert_action"]
            assert space.contains(action), (seed, action)
            nxt, _, terminated, truncated, info = env.step(action)
            t = task.transition(obs0, action, nxt, action, info["expert_action"], info)
            assert info["critique_codes"][1] == 1 and strict.label(t).optimal
            obs0, done = nxt, terminated or truncated
    env.close()
