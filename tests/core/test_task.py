import gymnasium as gym
import numpy as np
import pytest

import lcgym
from lcgym.core.task import InvalidActionError, UnknownTaskError, canonical_name, get_task


@pytest.mark.parametrize("name", ["boxclose", "BoxClose", "box-close", "lcgym/BoxClose-v0"])
def test_task_names_are_normalised(name):
    assert canonical_name(name) == "boxclose"
    assert get_task(name).env_id == "lcgym/BoxClose-v0"


def test_unknown_task_id_names_the_registered_tasks():
    registered = ", ".join(t.name for t in lcgym.list_tasks())
    with pytest.raises(UnknownTaskError, match=rf"unknown task 'hammerr'.*{registered}"):
        get_task("hammerr")


def test_unknown_env_id_is_a_gymnasium_error():
    with pytest.raises(gym.error.Error):
        gym.make("lcgym/NoSuchTask-v0")


def test_every_task_module_is_imported_and_registered():
    import pkgutil
    from pathlib import Path

    folder = Path(lcgym.tasks.__file__).parent
    modules = {m.name for m in pkgutil.iter_modules([str(folder)]) if not m.name.startswith("_")}
    assert set(lcgym.tasks.__all__) == modules
    assert lcgym.list_tasks() and all(t.env_id in gym.registry for t in lcgym.list_tasks())


def test_dataset_ids_follow_the_task_version():
    task = get_task("sweep")
    assert task.dataset_id("general") == f"lcgym/sweep/general-v{task.dataset_version}"
    with pytest.raises(ValueError, match="'expert' or 'general'"):
        task.dataset_id("mixed")


@pytest.mark.parametrize(
    ("action", "given"),
    [
        (None, r"got a NoneType"),
        ({"x": 1.0}, r"got a dict"),
        ("0.1", r"got a str"),
        (np.array(["a", "b", "c", "d"]), r"got an? array of dtype <U1"),
        (np.zeros(4, dtype=np.complex64), r"dtype complex64"),
        ([True, False, True, False], r"got a list of dtype bool"),
        (np.zeros(3), r"got shape \(3,\)"),
    ],
)
def test_check_action_names_the_task_the_expectation_and_the_input(action, given):
    task = get_task("sweep")
    pattern = r"^Sweep expects an action of shape \(4,\) with real .*\[target_x, .*grab_effort\]"
    with pytest.raises(InvalidActionError, match=pattern + ".*" + given):
        task.check_action(action)


def test_check_action_accepts_real_vectors_and_rejects_nan():
    task = get_task("sweep")
    out = task.check_action([0, 1, 0, 1])
    assert out.dtype == np.float64 and out.tolist() == [0.0, 1.0, 0.0, 1.0]
    with pytest.raises(InvalidActionError, match="Sweep action contains NaN"):
        task.check_action([0.0, 0.6, np.nan, 0.0])
    with pytest.raises(ValueError):  # still a ValueError for existing callers
        task.check_action(np.zeros(3))


def test_task_action_space_from_its_bounds():
    task = get_task("boxclose")
    space = task.action_space
    assert space.dtype == np.float32 and space.shape == (task.act_dim,)
    np.testing.assert_array_equal(space.low, np.float32(task.action_low))


def test_transition_holds_the_executed_clipped_action():
    task = get_task("boxclose")
    zeros = np.zeros(9)
    t = task.transition(zeros, np.array([2.0, 0.0, 0.3, 0.5]), zeros, np.zeros(4), np.zeros(4), {})
    np.testing.assert_allclose(t.action, [0.5, np.float32(0.4), 0.3, 0.5])
    assert t.action.dtype == np.float64
