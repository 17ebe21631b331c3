"""The suite every registered task passes: a new task is covered without editing any list.

Per task: Gymnasium's env checker, the registered spec and action bounds, determinism, fixed
info keys and dtypes, a small Minari round trip with exact relabelling, the expert's success
threshold (``Task.expert_success_threshold``), random actions mostly labelled bad, named
errors for bad actions, the task's recipe, card and docs section, and label quality: its last
label rule ranks expert > noisy (by noise) > random in good-<A> share (lcgym.data.label_quality).
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lcgym
from lcgym.core.task import InvalidActionError, Task
from lcgym.data import Behaviour, MixtureEntry, Recipe, build, load_episodes, load_recipe
from lcgym.data.label_quality import MARGIN, label_quality
from lcgym.data.relabel import relabel
from lcgym.utils import MissingDependencyError
from tests.tasks.rollouts import expert_rollouts, random_action_codes

ROOT = Path(__file__).resolve().parents[2]
TASKS = lcgym.list_tasks()
EXPERT_SEEDS = range(10_000, 10_010)


@pytest.fixture(params=TASKS, ids=[t.name for t in TASKS])
def task(request) -> Task:
    """Each registered task; skipped when its optional simulator is not installed."""
    spec: Task = request.param
    try:
        spec.make_base_env().close()
    except MissingDependencyError as err:
        pytest.skip(str(err))
    return spec


def rollout(task: Task, seed: int, steps: int = 6, policy: str = "random", **kwargs):
    env = gym.make(task.env_id, **kwargs)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [(obs, info)]
    for _ in range(steps):
        action = info["expert_action"] if policy == "expert" else env.action_space.sample()
        obs, _, terminated, truncated, info = env.step(action)
        trace.append((obs, info))
        if terminated or truncated:
            break
    env.close()
    return trace


def test_check_env_passes(task):
    env = gym.make(task.env_id)
    check_env(env.unwrapped, skip_render_check=True)
    check_env(env, skip_render_check=True)
    env.close()


def test_registered_spec_dimensions_and_action_bounds(task):
    spec = gym.spec(task.env_id)
    assert spec.entry_point == "lcgym.core.wrapper:make_labelled_env"
    assert spec.max_episode_steps == task.horizon
    env = gym.make(task.env_id)
    assert env.observation_space.shape == (task.obs_dim,)
    assert env.action_space == task.action_space == env.unwrapped.action_space
    assert env.get_wrapper_attr("labeler").schema is task.schema
    env.close()


def test_same_info_keys_and_dtypes_on_reset_and_every_step(task):
    trace = rollout(task, seed=3)
    reference = trace[0][1]
    for _, info in trace:
        assert set(info) == set(reference)
        for key, value in info.items():
            assert type(value) is type(reference[key]), key
            if isinstance(value, np.ndarray):
                assert (value.dtype, value.shape) == (reference[key].dtype, reference[key].shape)
    assert reference["critique"] == "" and reference["critique_reward"] == 0.0
    assert np.all(reference["critique_codes"] == -1)
    assert reference["critique_codes"].shape == (len(task.schema.heads),)
    assert reference["expert_action"].dtype == np.float32
    assert reference["expert_action"].shape == (task.act_dim,)
    assert all(info["critique"] for _, info in trace[1:])


def test_same_seed_same_observations_and_labels_other_seed_differs(task):
    a, b = rollout(task, seed=11), rollout(task, seed=11)
    for (obs_a, info_a), (obs_b, info_b) in zip(a, b, strict=True):
        np.testing.assert_array_equal(obs_a, obs_b)
        assert info_a["critique"] == info_b["critique"]
        np.testing.assert_array_equal(info_a["critique_codes"], info_b["critique_codes"])
    c = rollout(task, seed=12)
    assert not np.allclose(a[0][0], c[0][0])
    assert [i["critique"] for _, i in a] != [i["critique"] for _, i in c]


def test_minari_round_trip_and_exact_relabelling(task, minari_root):
    recipe = Recipe(
        task=task.name,
        seed=2,
        expert_episodes=1,
        mixture=(MixtureEntry(Behaviour("random", "random"), steps=30),),
    )
    ids, episodes = build(recipe, progress=False)
    assert ids == {k: task.dataset_id(k) for k in ("expert", "general")}
    loaded = load_episodes(ids["general"])
    assert len(loaded) == len(episodes) >= 2
    for original, back in zip(episodes, loaded, strict=True):
        assert back.seed == original.seed and back.labels == original.labels
        np.testing.assert_array_equal(back.observations, original.observations)
        np.testing.assert_array_equal(back.actions, original.actions)
        np.testing.assert_array_equal(back.codes, original.codes)
        assert set(back.infos) == set(original.infos)
        for key, value in original.infos.items():
            if isinstance(value, np.ndarray):
                assert back.infos[key].dtype == value.dtype, key
                np.testing.assert_array_equal(back.infos[key], value)
    assert [e.seed for e in load_episodes(ids["expert"])] == [episodes[0].seed]
    assert relabel(task.name, loaded) == [e.labels for e in loaded]


def test_expert_reaches_its_success_threshold(task):
    successes, good = expert_rollouts(task.env_id, EXPERT_SEEDS)
    assert np.mean(successes) >= task.expert_success_threshold
    assert np.mean(good) >= 0.9


def test_random_actions_are_mostly_labelled_bad(task):
    assert random_action_codes(task.env_id, 200)[:, 1].mean() < 0.5


def _bad_actions(n: int) -> dict[str, object]:
    return {
        "none": None,
        "dict": {"x": 0.0},
        "string": "0.1",
        "strings": ["0.1"] * n,
        "complex": np.zeros(n, dtype=np.complex128),
        "bool": np.ones(n, dtype=bool),
        "ragged": [[0.0], [0.0, 0.0]] + [0.0] * (n - 2),
        "short": np.zeros(n - 1, dtype=np.float32),
        "matrix": np.zeros((1, n)),
        "nan": np.full(n, np.nan),
    }


@pytest.mark.parametrize("kind", list(_bad_actions(2)))
def test_bad_actions_get_a_named_one_line_error(task, kind):
    env = gym.make(task.env_id)
    env.reset(seed=0)
    with pytest.raises(InvalidActionError) as caught:
        env.step(_bad_actions(task.act_dim)[kind])
    message = str(caught.value)
    assert "\n" not in message and message.startswith(task.title)
    assert isinstance(caught.value, ValueError) and isinstance(caught.value, TypeError)
    if kind == "nan":
        assert "NaN" in message
    else:
        assert f"shape ({task.act_dim},)" in message and "got " in message
    # integer actions of the right shape are valid
    env.step(np.zeros(task.act_dim, dtype=np.int64))
    env.close()


def test_task_has_its_recipe_card_and_docs_section(task):
    recipe = load_recipe(task.name)
    assert recipe.task == task.name and recipe.behaviours[0].is_expert
    card = ROOT / "datasets" / f"{task.name}.md"
    assert card.exists(), f"generate it: lcgym build {task.name} --card {card}"
    assert f"`{task.dataset_id('general')}`" in card.read_text()
    headings = [
        line
        for line in (ROOT / "docs" / "labels.md").read_text().splitlines()
        if line.startswith("## ")
    ]
    assert any(task.title in line for line in headings), "docs/labels.md needs a section"


SUITE_ROLLOUTS: dict[str, tuple[int, int, tuple[float, ...]]] = {
    "blockpush": (3, 40, (0.1, 0.3)),
    "peginsert": (3, 30, (0.1, 0.3)),
    "boxclose": (15, 50, (0.1, 0.3)),
}
"""(episodes, steps, noise levels) per behaviour where it differs from SUITE_DEFAULT_ROLLOUTS:
BlockPush and PegInsert, whose steps cost 0.05-0.5 s, the first 30-40 steps of 3 episodes
(noise 0.3 against random by 4-8 points there, 20-40 s; their cards have the full table);
BoxClose: 15 episodes, as its strict rule separates noise 0.3 from random by 3-5 points (5
episodes: 0.7); every other task: SUITE_DEFAULT_ROLLOUTS (the cards' noise 0.05 is left out:
a sign rule barely sees it)."""
SUITE_DEFAULT_ROLLOUTS = (5, 50, (0.1, 0.3))


def test_last_label_rule_ranks_expert_noisy_random(task):
    """Where the paper's rule cannot rank the behaviours (Sweep, BoxClose, Hammer, Relocate) or
    labels random steps good half the time (PegInsert), the task lists a stricter rule last
    (docs/labels.md)."""
    rule = task.rule_names[-1]
    episodes, steps, noises = SUITE_ROLLOUTS.get(task.name, SUITE_DEFAULT_ROLLOUTS)
    quality = label_quality(task, rules=(rule,), noises=noises, episodes=episodes, max_steps=steps)
    assert quality.ranked(MARGIN, rule), f"{rule!r}: " + "; ".join(quality.failures(MARGIN, rule))
