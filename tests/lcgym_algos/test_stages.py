"""lcgym_algos/bench/stages.py: per-<T>-stage facts of a dataset and of a policy's episodes."""

import numpy as np

from lcgym.core.task import get_task
from lcgym.data import build, tiny_recipe
from lcgym_algos.bench.stages import data_stages, rollout_stages, stage_facts, stage_table

BOXCLOSE = get_task("boxclose")


class StayLearner:
    """Commands the hand where it is, gripper half closed: the hand never moves."""

    def session(self, n_envs):
        return self

    def reset(self, env_index, obs):
        del env_index, obs

    def act(self, obs, active):
        return np.concatenate([obs[:, :3], np.full((len(obs), 1), 0.5)], axis=1)

    def observe(self, env_index, info):
        del env_index, info


def test_stage_facts_split_the_steps_by_stage():
    stages = np.array([0, 0, 2])
    gaps = np.array([[3.0, 4.0], [0.0, 0.0], [1.0, 0.0]])
    rows = stage_facts(stages, gaps, np.array([True, False, True]), 3)
    assert [r["steps"] for r in rows] == [2, 0, 1]
    assert rows[0]["rms_gap"] == np.sqrt(25 / 2) and rows[0]["good_share"] == 0.5
    assert rows[1] == {"steps": 0, "rms_gap": None, "good_share": None}


def test_an_expert_dataset_has_no_gap_and_covers_every_stage(tmp_path):
    _, episodes = build(tiny_recipe("boxclose"), root=tmp_path, progress=False)
    expert = [e for e in episodes if e.is_expert]
    facts = data_stages(BOXCLOSE, expert)
    assert facts["steps"] == sum(e.steps for e in expert)
    assert sum(r["steps"] for r in facts["stages"]) == facts["steps"]
    assert all(r["steps"] and r["rms_gap"] == 0.0 for r in facts["stages"])


def test_a_hand_that_stays_never_leaves_the_first_stage_and_is_judged_good():
    # the paper's <A> rule (good iff the hand is no farther from pi_E's target) calls a hand
    # that does not move good: the hovering that stalls DP on the pseudo-expert partitions
    report = rollout_stages(BOXCLOSE, StayLearner(), episodes=2)
    assert report["success"] == 0.0 and report["mean_length"] == BOXCLOSE.horizon
    first, *later = report["stages"]
    assert first["episodes_reaching"] == 1.0 and first["steps"] == 2 * BOXCLOSE.horizon
    assert first["good_share"] > 0.9
    assert all(r["episodes_reaching"] == 0.0 and r["steps"] == 0 for r in later)
    no_data = {"steps": 0, "stages": [{"steps": 0, "rms_gap": None, "good_share": None}] * 3}
    table = stage_table(BOXCLOSE, no_data, report)
    assert f"| fetch | 0.0% | – | – | 100.0% | {BOXCLOSE.horizon:.1f} |" in table
