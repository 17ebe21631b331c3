"""Parking label rules (label-rules.md §3 with the listed fixes), observation and expert."""

import math

import numpy as np
import pytest

from lcgym.core.task import Transition
from lcgym.core.templates import NEGATIVE, POSITIVE
from lcgym.data.collection import EVAL_SEED_OFFSET
from lcgym.tasks.parking import (
    ParkingExpert,
    ParkingLabeler,
    ParkingTaskEnv,
    angle_difference,
    drive_phrases,
    parking_stage,
    same_signs,
)
from lcgym.utils import MissingCheckpointError
from tests.tasks.rollouts import expert_episode

pytest.importorskip("highway_env")


def state(x=0.0, y=0.0, speed=0.0, heading=0.0, goal=(0.3, 0.14), goal_heading=math.pi / 2):
    """A flat 18-D observation (scaled units) of a car and a goal spot."""
    direction = np.array([math.cos(heading), math.sin(heading)])
    car = np.array([x, y, *(speed * direction / 5.0), *direction])
    spot = np.array([*goal, 0.0, 0.0, math.cos(goal_heading), math.sin(goal_heading)])
    return np.concatenate([car, car, spot])


def test_angle_difference_wraps():
    assert angle_difference(0.1, 2 * math.pi - 0.1) == pytest.approx(0.2)
    assert angle_difference(math.pi, -math.pi) == pytest.approx(0.0)
    assert angle_difference(0.0, math.pi) == pytest.approx(math.pi)


@pytest.mark.parametrize(
    ("obs", "stage"),
    [
        (state(heading=0.0), 0),  # 90° off the goal heading: align first
        (state(heading=math.pi / 2 - 0.3), 1),  # aligned, 33 m away
        (state(x=0.26, y=0.12, heading=math.pi / 2 + 1.2), 2),  # 69° off, within 7 m
        (state(x=0.26, y=0.12, heading=-math.pi / 2), 0),  # backwards into the spot
    ],
)
def test_stages_from_true_headings_and_the_7_m_radius(obs, stage):
    assert parking_stage(obs) == stage


@pytest.mark.parametrize(
    ("obs", "previous", "stage"),
    [
        (state(heading=math.pi / 2 + 1.4), 1, 1),  # 80° off: still aligned after "approach"
        (state(heading=math.pi / 2 + 1.4), 0, 0),  # ... but not aligned yet after "align"
        (state(heading=math.pi / 2 + 1.9), 1, 0),  # 109° off: past the 108° release
        (state(x=0.225, y=0.14, heading=math.pi / 2), 2, 2),  # 7.5 m after "park": parking
        (state(x=0.225, y=0.14, heading=math.pi / 2), 1, 1),  # ... not yet after "approach"
        (state(x=0.21, y=0.14, heading=math.pi / 2), 2, 1),  # 9 m: past the 8 m release
    ],
)
def test_stage_hysteresis(obs, previous, stage):
    assert parking_stage(obs, previous) == stage


def test_labeler_carries_the_stage_and_reset_clears_it():
    labeler = ParkingLabeler()
    swung, far = state(heading=math.pi / 2 + 1.4), state(heading=math.pi / 2 + 1.4)
    action = np.array([0.3, 0.2])

    def step(obs):
        return labeler.label(Transition(obs, action, obs, action, action, {"crashed": False}))

    labeler.reset(state(heading=math.pi / 2), {})
    assert step(swung).stage == 1  # the turn-in swings past 72°: stays "approach"
    labeler.reset(far, {})
    assert step(far).stage == 0


def test_expert_turn_ins_no_longer_regress_to_align():
    """Held-out seeds whose expert episodes went approach → align under v0 (no hysteresis)."""
    for seed in (17, 18, 22):
        codes, success = expert_episode("lcgym/Parking-v0", EVAL_SEED_OFFSET + seed)
        stages = codes[:, 0]
        assert success and stages[-1] == 2
        assert np.all(np.diff(stages) >= 0), (seed, stages)


def test_action_is_bad_only_on_an_opposite_sign():
    expert = np.array([0.5, -0.2])
    assert same_signs(np.array([0.1, -0.9]), expert)
    assert same_signs(np.array([0.0, 0.0]), expert)  # zero is never bad
    assert not same_signs(np.array([-0.1, -0.2]), expert)
    assert not same_signs(np.array([0.5, 0.3]), expert)


@pytest.mark.parametrize(
    ("speed", "expert", "slots"),
    [
        (2.0, (0.5, 0.3), ["forward", "right"]),
        (2.0, (-0.5, -0.3), ["slow", "left"]),  # moving forward, expert brakes
        (-2.0, (-0.5, 0.0), ["backward"]),
        (-2.0, (0.5, 0.0), ["slow"]),
        (0.0, (0.5, 0.0), ["forward"]),  # stationary: from the throttle sign (fix)
        (0.0, (-0.5, 0.0), ["backward"]),
        (0.0, (0.0, -1.0), ["slow", "left"]),
    ],
)
def test_throttle_and_steer_phrases(speed, expert, slots):
    items = drive_phrases(state(speed=speed, heading=2.5), np.array(expert))
    assert [g.slot for g in items] == slots


def test_label_assembly_and_connectives():
    labeler = ParkingLabeler()
    obs = state(speed=1.0, heading=math.pi / 2)
    critique = labeler.label(
        Transition(
            obs,
            np.array([-0.4, 0.2]),
            obs,
            np.array([0.3, 0.2]),
            np.array([-0.3, -0.2]),
            {"crashed": False},
        )
    )
    assert critique.stage == 1 and not critique.optimal
    text = critique.with_text(np.random.default_rng(3)).text
    sentences = text.split(". ")
    assert sentences[0].endswith("to the parking spot")
    connectives = [s.split(", ")[0] for s in sentences[1:]]
    assert connectives[0] in NEGATIVE and all(c in POSITIVE for c in connectives[1:])
    np.testing.assert_array_equal(critique.schema.parse(text), critique.codes)
    heads = critique.schema.heads
    assert [h.name for h in heads[2:7]] == ["forward", "backward", "slow", "right", "left"]


def test_crash_overrides_the_label():
    labeler = ParkingLabeler()
    obs = state(speed=1.0)
    critique = labeler.label(
        Transition(
            obs,
            np.array([0.3, 0.2]),
            obs,
            np.array([0.3, 0.2]),
            np.array([0.3, 0.2]),
            {"crashed": True},
        )
    )
    assert not critique.optimal and [g.slot for g in critique.guidance] == ["crash"]
    text = critique.with_text(np.random.default_rng(0)).text
    first, rest = text.split(". ", 1)
    assert first.startswith("The action is not ")
    assert rest.split(", ", 1)[0] in POSITIVE
    assert rest.endswith("the car is crashed, you should be more careful.")
    # coded as label-rules §10 reads it: its stage, <A> bad, no <M> (7 heads as in the paper)
    assert len(critique.schema.heads) == 7
    np.testing.assert_array_equal(critique.codes, [critique.stage, 0, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(critique.schema.parse(text), [-1, 0, 0, 0, 0, 0, 0])


def test_numpy_observation_equals_the_pandas_path():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, size=(120, 2))
    traces = []
    for numpy_observation in (True, False):
        env = ParkingTaskEnv(numpy_observation=numpy_observation)
        obs, _ = env.reset(seed=7)
        trace = [obs]
        for action in actions:
            obs, _, terminated, _, _ = env.step(action)
            trace.append(obs)
            if terminated:
                trace.append(env.reset(seed=8)[0])
        traces.append(np.array(trace))
    np.testing.assert_array_equal(traces[0], traces[1])


def test_missing_checkpoint_names_the_training_script(tmp_path):
    with pytest.raises(MissingCheckpointError, match=r"scripts/train_parking_expert\.py"):
        ParkingExpert(tmp_path / "absent.npz")


def test_exported_actor_matches_stable_baselines3(tmp_path):
    pytest.importorskip("stable_baselines3")
    import importlib.util
    import sys
    from pathlib import Path

    from gymnasium.wrappers import TimeLimit
    from stable_baselines3 import SAC, HerReplayBuffer

    from lcgym.tasks.parking import flatten, make_goal_env

    script = Path(__file__).parents[2] / "scripts" / "train_parking_expert.py"
    spec = importlib.util.spec_from_file_location("train_parking_expert", script)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    env = TimeLimit(make_goal_env(), 80)
    model = SAC(
        "MultiInputPolicy",
        env,
        replay_buffer_class=HerReplayBuffer,
        policy_kwargs={"net_arch": [16, 16]},
        buffer_size=1000,
        seed=0,
    )
    module.export_actor(model, tmp_path / "actor.npz", {"seed": 0})
    expert = ParkingExpert(tmp_path / "actor.npz")
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        reference, _ = model.predict(obs, deterministic=True)
        np.testing.assert_allclose(expert.act(flatten(obs)), reference, atol=1e-5)
        obs, *_ = env.step(reference)
    assert expert.metadata == {"seed": 0}
