import numpy as np
import pytest

from lcgym.data import Behaviour, load_recipe


def test_scaled_recipe_keeps_proportions():
    recipe = load_recipe("boxclose")
    small = recipe.scaled(0.01)
    assert small.expert_episodes == 5
    assert [e.steps for e in small.mixture] == [-(-e.steps // 100) for e in recipe.mixture]
    with pytest.raises(ValueError, match="positive"):
        recipe.scaled(0)


def test_bad_recipes_are_rejected(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('task = "boxclose"\n')
    with pytest.raises(ValueError, match="missing field 'expert_episodes'"):
        load_recipe(path)
    path.write_text(
        'task = "boxclose"\nexpert_episodes = 1\n'
        '[[mixture]]\nname = "x"\nkind = "greedy"\nsteps = 1\n'
    )
    with pytest.raises(ValueError, match="unknown behaviour kind 'greedy'"):
        load_recipe(path)
    with pytest.raises(FileNotFoundError):
        load_recipe(tmp_path / "missing.toml")


def test_behaviours_stay_in_the_action_box_and_are_seeded():
    low, high = np.array([-0.5, 0.4, 0.05, -1.0]), np.array([0.5, 1.0, 0.5, 1.0])
    expert = np.array([0.45, 0.5, 0.1, 1.0])
    for behaviour in (
        Behaviour("n", "noisy", noise=0.5),
        Behaviour("e", "epsilon", epsilon=0.5),
        Behaviour("r", "random"),
    ):
        a = [behaviour.act(expert, low, high, np.random.default_rng(3)) for _ in range(2)]
        np.testing.assert_array_equal(a[0], a[1])
        actions = np.stack(
            [behaviour.act(expert, low, high, np.random.default_rng(s)) for s in range(50)]
        )
        assert np.all(actions >= low.astype(np.float32)) and np.all(
            actions <= high.astype(np.float32)
        )
        assert actions.dtype == np.float32
    np.testing.assert_array_equal(
        Behaviour("x", "expert").act(expert, low, high, np.random.default_rng(0)),
        expert.astype(np.float32),
    )
    eps = np.stack(
        [
            Behaviour("e", "epsilon", epsilon=0.3).act(expert, low, high, np.random.default_rng(s))
            for s in range(200)
        ]
    )
    share_expert = np.mean(np.all(eps == expert.astype(np.float32), axis=1))
    assert 0.6 < share_expert < 0.8
