"""Hammer and Relocate: the DAPG experts in numpy and the label rules (label-rules.md §7)."""

import json

import gymnasium as gym
import numpy as np
import pytest

from lcgym.core.task import Transition, get_task
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.utils import MissingCheckpointError

pytest.importorskip("gymnasium_robotics")

from lcgym.tasks.adroit import (
    CHECKPOINTS,
    AdroitTaskEnv,
    DapgExpert,
    HammerLabeler,
    RelocateLabeler,
    StrictHammerLabeler,
    StrictRelocateLabeler,
    axis_phrases,
    joint_scale,
)


@pytest.mark.parametrize(("name", "obs_dim", "act_dim"), [("hammer", 46, 26), ("relocate", 39, 30)])
def test_the_committed_experts_are_the_dapg_mlps_with_their_provenance(name, obs_dim, act_dim):
    expert = DapgExpert(name)
    assert [w.shape for w, _ in expert.layers] == [(32, obs_dim), (32, 32), (act_dim, 32)]
    assert expert.metadata["license"] == "Apache-2.0" and len(expert.metadata["sha256"]) == 64
    assert expert.metadata["source"].endswith("aravindr93/hand_dapg")
    obs = np.random.default_rng(0).normal(size=(5, obs_dim))
    x = (obs - expert.in_shift) / (expert.in_scale + 1e-8)
    (w0, b0), (w1, b1), (w2, b2) = expert.layers
    y = (np.tanh(np.tanh(x @ w0.T + b0) @ w1.T + b1) @ w2.T + b2) * expert.out_scale
    np.testing.assert_allclose(expert.act(obs), np.clip(y + expert.out_shift, -1, 1), atol=1e-6)
    assert json.loads(json.dumps(expert.metadata)) == expert.metadata


def test_a_missing_checkpoint_names_the_conversion_script(tmp_path):
    with pytest.raises(MissingCheckpointError, match=r"convert_dapg_policy\.py"):
        DapgExpert("hammer", checkpoint=tmp_path / "nope.npz")
    assert (CHECKPOINTS / "hammer_dapg.npz").exists()


def hammer_obs(palm=(0.0, 0.0, 0.2), hammer=(0.0, 0.0, 0.02), nail=(0.1, 0.3, 0.2), force=0.0):
    obs = np.zeros(46)
    obs[33:36], obs[36:39], obs[42:45], obs[45] = palm, hammer, nail, force
    return obs


def transition(obs, next_obs, action=None, expert=None, **info):
    n = 26 if len(obs) == 46 else 30
    expert = np.zeros(n, dtype=np.float32) if expert is None else np.asarray(expert, np.float32)
    action = expert.astype(np.float64) if action is None else np.asarray(action, np.float64)
    return Transition(obs, action, next_obs, expert, expert, {"success": False, **info})


HAMMER_INFO = {"head_pos": np.array([0.0, 0.0, 0.02]), "nail_goal_pos": np.array([0.1, 0.4, 0.2])}


def test_hammer_get_stage_measures_the_palm_approaching_a_resting_hammer():
    labeler = HammerLabeler()
    labeler.t = 6
    start = hammer_obs(palm=(0.0, 0.0, 0.20))
    closer = hammer_obs(palm=(0.0, 0.0, 0.15))
    assert labeler.stage(transition(start, closer, **HAMMER_INFO)) == 0
    # the reference's ‖h₁ − p₁‖ − ‖h₀ − p₁‖ is 0 with the hammer at rest: always bad
    assert labeler.optimal(transition(start, closer, **HAMMER_INFO))
    assert not labeler.optimal(transition(closer, closer, **HAMMER_INFO))
    labeler.t = 3  # the first steps are exempt
    assert labeler.optimal(transition(closer, closer, **HAMMER_INFO))


def test_hammer_stages_and_lift_points_up():
    labeler = HammerLabeler()
    held = hammer_obs(palm=(0.0, 0.0, 0.05), hammer=(0.0, 0.0, 0.03))
    mismatch = np.zeros(26)
    mismatch[:2] = 1.0  # arm far from the expert's
    t = transition(held, held, action=mismatch, **HAMMER_INFO)
    assert labeler.stage(t) == 1  # near the hammer, not lifted
    assert [(g.slot, g.value) for g in labeler.guidance(t)] == [("z", 1)]  # "up", not "forward"
    assert not labeler.optimal(t)
    done = {**HAMMER_INFO, "nail_goal_pos": np.array([0.1, 0.3, 0.205])}
    assert labeler.stage(transition(held, held, **done)) == 3


def test_hammer_pull_back_when_the_nail_is_hit_but_does_not_move():
    labeler = HammerLabeler()
    hit = hammer_obs(palm=(0.1, 0.3, 0.25), hammer=(0.1, 0.3, 0.22), force=0.5)
    info = {**HAMMER_INFO, "head_pos": np.array([0.1, 0.29, 0.2])}
    items = labeler.guidance(transition(hit, hit, **info))
    assert [g.slot for g in items] == ["pull_back"]


def relocate_obs(palm_ball=(0.3, 0.0, 0.0), ball_target=(0.2, 0.0, 0.2)):
    obs = np.zeros(39)
    obs[30:33], obs[36:39] = palm_ball, ball_target
    obs[33:36] = np.add(palm_ball, ball_target)  # palm − target
    return obs


def test_relocate_far_progress_is_good_only_beyond_a_millimetre():
    labeler = RelocateLabeler()
    far, nearer = relocate_obs((0.30, 0, 0)), relocate_obs((0.298, 0, 0))
    random_action = np.ones(30)
    assert labeler.stage(transition(far, nearer, action=random_action, ball_pos=np.zeros(3))) == 0
    assert labeler.optimal(transition(far, nearer, action=random_action, ball_pos=np.zeros(3)))
    jitter = relocate_obs((0.2995, 0, 0))
    assert not labeler.optimal(transition(far, jitter, action=random_action, ball_pos=np.zeros(3)))
    assert labeler.optimal(transition(far, jitter, ball_pos=np.zeros(3)))  # the expert's action
    stuck = transition(far, far, action=random_action, ball_pos=np.zeros(3))
    assert not labeler.optimal(stuck)
    assert [(g.slot, g.value) for g in labeler.guidance(stuck)] == [("x", 2)]  # toward the ball


def test_relocate_carrying_is_judged_by_the_ball_nearing_the_target():
    labeler = RelocateLabeler()
    carried = relocate_obs((0.01, 0, 0), (0.2, 0, 0.1))
    further = relocate_obs((0.01, 0, 0), (0.21, 0, 0.1))
    lifted = {"ball_pos": np.array([0.0, 0.0, 0.1])}
    t = transition(carried, further, action=np.ones(30), **lifted)
    assert labeler.stage(t) == 2 and not labeler.optimal(t)
    assert {g.slot for g in labeler.guidance(t)} == {"x", "z", "grasp"}
    assert labeler.optimal(transition(further, carried, action=np.ones(30), **lifted))


def test_axis_phrases_use_the_shared_convention():
    items = axis_phrases(np.array([0.2, -0.2, 0.05]), 0.1)
    assert [(g.slot, g.value) for g in items] == [("x", 1), ("y", 2)]  # left, backward


@pytest.mark.parametrize("name", ["hammer", "relocate"])
def test_a_state_from_get_env_state_restores_its_observation(name):
    env = AdroitTaskEnv(name)
    env.reset(seed=1)
    expert = DapgExpert(name)
    for _ in range(5):
        obs, *_ = env.step(expert.act(env.adroit._get_obs()))
    state = env.adroit.get_env_state()
    restored, _ = env.reset(seed=2, options={"initial_state_dict": state})
    np.testing.assert_array_equal(env.adroit.data.qpos, state["qpos"])
    joints = 27 if name == "hammer" else 30
    np.testing.assert_allclose(restored[:joints], obs[:joints], atol=1e-12)
    # positions come from the kinematics of the restored qpos; after a step MuJoCo's are the
    # previous sub-step's (gymnasium-robotics runs no mj_forward), so they differ by < 5 mm
    np.testing.assert_allclose(restored[joints:], obs[joints:], atol=5e-3)
    env.close()


def test_relocate_never_labels_the_experts_own_action_bad():
    labeler = RelocateLabeler()
    far = relocate_obs((0.30, 0, 0))
    stuck = transition(far, far, ball_pos=np.zeros(3))  # the expert's action, no progress
    assert labeler.stage(stuck) == 0 and labeler.optimal(stuck)
    assert labeler.guidance(stuck) == []  # and no correction attached
    carried = relocate_obs((0.01, 0, 0), (0.2, 0, 0.1))
    further = relocate_obs((0.01, 0, 0), (0.21, 0, 0.1))
    back = transition(carried, further, ball_pos=np.array([0.0, 0.0, 0.1]))
    assert labeler.stage(back) == 2 and labeler.optimal(back)


@pytest.mark.parametrize("name", ["hammer", "relocate"])
def test_the_strict_rule_is_the_last_and_is_offered_by_the_env(name):
    task = get_task(name)
    assert task.rule_names == ("paper", "strict")
    assert isinstance(task.labeler("strict"), StrictHammerLabeler | StrictRelocateLabeler)
    assert task.label_rules[-1].departure


def along_the_expert(name, obs, expert, shift):
    """An action ê + shift · ĉ, ĉ the unit expert-commanded joint displacement at ``obs``."""
    centre, half = joint_scale(name)
    commanded = expert - (obs[: len(centre)] - centre) / half
    return expert + shift * commanded / np.linalg.norm(commanded)


@pytest.mark.parametrize("name", ["hammer", "relocate"])
def test_strict_labels_a_step_against_the_experts_motion_bad_where_the_threshold_says_good(name):
    strict = get_task(name).labeler("strict")
    paper = get_task(name).labeler()
    if name == "hammer":
        obs = hammer_obs(palm=(0.0, 0.0, 0.05), hammer=(0.0, 0.0, 0.03))  # lift: no override
        info = HAMMER_INFO
    else:
        obs, info = relocate_obs((0.03, 0, 0)), {"ball_pos": np.zeros(3)}  # grip: no override
    expert = np.linspace(-0.5, 0.5, 26 if name == "hammer" else 30).astype(np.float32)
    own = transition(obs, obs, expert=expert, **info)
    assert strict.optimal(own) and paper.optimal(own)
    back = along_the_expert(name, obs, expert.astype(np.float64), -0.5)  # RMS 0.5/√n < 0.14
    t = transition(obs, obs, action=back, expert=expert, **info)
    assert paper.optimal(t) and not strict.optimal(t)
    slight = along_the_expert(name, obs, expert.astype(np.float64), 0.05)
    assert strict.optimal(transition(obs, obs, action=slight, expert=expert, **info))


def test_strict_keeps_the_no_progress_override_except_on_the_experts_own_action():
    strict = get_task("relocate").labeler("strict")
    far = relocate_obs((0.30, 0, 0))
    expert = np.full(30, 0.2, dtype=np.float32)
    stuck = transition(far, far, expert=expert, ball_pos=np.zeros(3))
    assert strict.optimal(stuck)
    near_expert = along_the_expert("relocate", far, expert.astype(np.float64), 0.05)
    assert not strict.optimal(
        transition(far, far, action=near_expert, expert=expert, ball_pos=np.zeros(3))
    )
    nearer = relocate_obs((0.29, 0, 0))
    assert strict.optimal(
        transition(far, nearer, action=near_expert, expert=expert, ball_pos=np.zeros(3))
    )
    # the paper's far-away shortcut does not apply: a random action that nears the ball is bad
    assert not strict.optimal(
        transition(far, nearer, action=-expert, expert=expert, ball_pos=np.zeros(3))
    )


@pytest.mark.parametrize("name", ["hammer", "relocate"])
def test_the_experts_steps_are_good_under_both_rules(name):
    task = get_task(name)
    for rule in task.rule_names:
        env = gym.make(task.env_id, label_rule=rule)
        # Relocate -v0 labelled 5 of the expert's 37 steps on the first seed bad, 1 of 49 on
        # the second (the go stage's no-progress override)
        for seed in (EVAL_SEED_OFFSET + 12, EVAL_SEED_OFFSET + 14):
            _, info = env.reset(seed=seed)
            done = False
            while not done:
                _, _, terminated, truncated, info = env.step(info["expert_action"])
                assert info["critique_codes"][1] == 1, (rule, seed)
                done = terminated or truncated
        env.close()
