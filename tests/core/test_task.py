import gymnasium as gym
import numpy as np
import pytest

import lcgym
from lcgym.core.task import UnknownTaskError, canonical_name, get_task


@pytest.mark.parametrize("name", ["boxclose", "BoxClose", "box-close", "lcgym/BoxClose-v0"])
def test_task_names_are_normalised(name):
    assert canonical_name(name) == "boxclose"
    assert get_task(name).env_id == "lcgym/BoxClose-v0"


def test_unknown_task_id_names_the_registered_tasks():
    registered = "boxclose, maze, parking, sweep"
    with pytest.raises(UnknownTaskError, match=rf"unknown task 'hammerr'.*{registered}"):
        get_task("hammerr")


def test_unknown_env_id_is_a_gymnasium_error():
    with pytest.raises(gym.error.Error):
        gym.make("lcgym/NoSuchTask-v0")


@pytest.mark.parametrize(("task", "obs", "act"), [("sweep", 9, 4), ("boxclose", 9, 4)])
def test_dimensions_match_the_paper(task, obs, act):
    spec = get_task(task)
    assert (spec.obs_dim, spec.act_dim, spec.horizon) == (obs, act, 30)
    assert spec.dataset_id("general") == f"lcgym/{task}/general-v0"


def test_check_action_rejects_wrong_shape_and_nan():
    task = lcgym.get_task("sweep")
    with pytest.raises(ValueError, match=r"shape \(4,\).*got shape \(3,\)"):
        task.check_action(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        task.check_action([0.0, 0.6, np.nan, 0.0])
    with pytest.raises(ValueError, match="'expert' or 'general'"):
        task.dataset_id("mixed")
