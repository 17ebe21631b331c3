import hashlib
import json
from pathlib import Path
from typing import ClassVar

import gymnasium as gym
import minari
import numpy as np
import pytest

import lcgym.data.collection as collect_module
from lcgym.core.task import get_task
from lcgym.core.wrapper import LanguageLabelWrapper
from lcgym.data import (
    MissingLabelsError,
    build,
    load_episodes,
    render_card,
    tiny_recipe,
)
from lcgym.data.episodes import INFO_FIELDS, from_minari_episode

EXPERT_ID = get_task("boxclose").dataset_id("expert")
GENERAL_ID = get_task("boxclose").dataset_id("general")


class Interrupted(Exception):
    """Stands for a crash or Ctrl-C in the middle of a build."""


def tiny(task="boxclose", seed=0):
    return tiny_recipe(task, seed, expert_episodes=2, noisy_steps=20, random_steps=20)


def hdf5_digest(root: Path, dataset_id: str) -> str:
    data = root / dataset_id / "data" / "main_data.hdf5"
    return hashlib.sha256(data.read_bytes()).hexdigest()


def test_minari_round_trip_keeps_text_codes_and_behaviours(minari_root):
    ids, episodes = build(tiny(), progress=False)
    assert ids == {"expert": EXPERT_ID, "general": GENERAL_ID}
    general = minari.load_dataset(GENERAL_ID)
    expert = minari.load_dataset(EXPERT_ID)
    assert expert.total_episodes == 2
    assert general.total_episodes == len(episodes)
    assert general.total_steps == sum(e.steps for e in episodes) >= 2 + 40
    loaded = load_episodes(general)
    for original, back in zip(episodes, loaded, strict=True):
        assert back.labels == original.labels
        assert all(isinstance(t, str) and t for t in back.labels)
        np.testing.assert_array_equal(back.codes, original.codes)
        np.testing.assert_array_equal(back.observations, original.observations)
        np.testing.assert_array_equal(back.actions, original.actions)
        assert back.seed == original.seed
        assert set(back.infos) == set(INFO_FIELDS)
    # D_E ⊂ D_G, and is_expert marks exactly the expert episodes.
    expert_eps = load_episodes(expert)
    assert all(e.is_expert for e in expert_eps)
    assert [e.seed for e in expert_eps] == [e.seed for e in loaded if e.is_expert]
    assert sorted({e.behaviour for e in loaded}) == [0, 1, 2]


def test_metadata_and_recovered_environment(minari_root, monkeypatch):
    monkeypatch.setenv("LCGYM_AUTHOR_EMAIL", "someone@example.org")
    _, episodes = build(tiny(), progress=False)
    dataset = minari.load_dataset(GENERAL_ID)
    meta = dataset.storage.metadata
    assert meta["author"] == {"lcgym developers"}
    assert meta["author_email"] == {"someone@example.org"}
    assert meta["code_permalink"].startswith("lcgym ") and "source sha256" in meta["code_permalink"]
    # reference scores measured on the build: random episodes → 0, expert episodes → 1
    expert = np.mean([e.rewards.sum() for e in episodes if e.is_expert])
    random = np.mean([e.rewards.sum() for e in episodes if e.behaviour == 2])
    assert meta["ref_max_score"] == pytest.approx(expert)
    assert meta["ref_min_score"] == pytest.approx(random)
    assert minari.get_normalized_score(dataset, np.array([expert, random])) == pytest.approx([1, 0])
    assert "general dataset" in meta["description"]
    assert any(r.startswith("metaworld") for r in meta["requirements"])
    assert meta["lcgym"]["behaviours"] == ["expert", "noisy-0.05", "random"]
    assert meta["lcgym"]["heads"][0]["name"] == "stage"
    env = dataset.recover_environment()
    eval_env = dataset.recover_environment(eval_env=True)
    for e in (env, eval_env):
        assert e.spec.id == "lcgym/BoxClose-v0"
        _, info = e.reset(seed=123)
        _, _, _, _, info = e.step(info["expert_action"])
        assert info["critique"]
    wrapper = env
    while not isinstance(wrapper, LanguageLabelWrapper):
        wrapper = wrapper.env
    assert wrapper.task.name == "boxclose"


def test_same_seed_same_dataset_files_different_seed_differs(tmp_path):
    roots = [tmp_path / name for name in ("a", "b", "c")]
    build(tiny(seed=0), root=roots[0], progress=False)
    build(tiny(seed=0), root=roots[1], progress=False)
    build(tiny(seed=1), root=roots[2], progress=False)
    for kind in ("expert", "general"):
        dataset_id = get_task("boxclose").dataset_id(kind)
        assert hdf5_digest(roots[0], dataset_id) == hdf5_digest(roots[1], dataset_id)
        assert hdf5_digest(roots[0], dataset_id) != hdf5_digest(roots[2], dataset_id)


def test_existing_dataset_is_not_overwritten_without_flag(minari_root):
    build(tiny(), progress=False)
    with pytest.raises(FileExistsError, match="overwrite"):
        build(tiny(), progress=False)
    build(tiny(seed=3), overwrite=True, progress=False)
    seeds = [e.seed for e in load_episodes(EXPERT_ID)]
    assert seeds == [3_000_000, 3_000_001]


def test_interrupted_write_leaves_no_dataset(minari_root, monkeypatch):
    calls = []
    original = collect_module._create

    def failing_create(dataset_id, *args, **kwargs):
        calls.append(dataset_id)
        original(dataset_id, *args, **kwargs)
        if dataset_id == GENERAL_ID:
            raise Interrupted("simulated interruption")

    monkeypatch.setattr(collect_module, "_create", failing_create)
    with pytest.raises(Interrupted):
        build(tiny(), progress=False)
    assert len(calls) == 2
    assert not (minari_root / EXPERT_ID).exists()
    assert not (minari_root / GENERAL_ID).exists()
    assert not list(minari_root.glob(".lcgym-staging-*"))


def test_interrupted_collection_resumes_from_the_cache(minari_root, monkeypatch):
    recipe = tiny()
    reference = collect_module.collect(recipe, progress=False)
    seen = []
    crashed = []
    original = collect_module.collect_episode

    def flaky(env, behaviour, behaviour_id, seed, rng):
        seen.append(behaviour_id)
        if behaviour_id == 2 and not crashed:
            crashed.append(True)
            raise Interrupted("simulated interruption in the random entry")
        return original(env, behaviour, behaviour_id, seed, rng)

    monkeypatch.setattr(collect_module, "collect_episode", flaky)
    with pytest.raises(Interrupted):
        build(recipe, progress=False)
    finished = seen.copy()
    seen.clear()
    _, episodes = build(recipe, progress=False)
    assert 0 not in seen and 1 not in seen  # the expert and noisy entries came from the cache
    assert 0 in finished and 1 in finished
    assert [e.labels for e in episodes] == [e.labels for e in reference]
    assert not list((minari_root / ".lcgym-cache").iterdir())


def test_dataset_without_label_fields_is_a_clear_error(minari_root):
    env = gym.make("lcgym/Sweep-v0")

    class Bare:
        seed = 0
        observations = np.zeros((2, 9))
        actions = np.zeros((1, 4))
        rewards = np.zeros(1)
        terminations = np.zeros(1, dtype=bool)
        truncations = np.zeros(1, dtype=bool)
        infos: ClassVar[dict] = {"success": np.zeros(2, dtype=bool)}

    with pytest.raises(MissingLabelsError, match=r"no lcgym label fields.*critique"):
        from_minari_episode(Bare(), "someone/else-v0")
    env.close()


def test_card_reports_sizes_mixture_and_label_stats(minari_root):
    recipe = tiny()
    _, episodes = build(recipe, progress=False)
    card = render_card(recipe, episodes, "lcgym build boxclose --scale tiny")
    assert "`lcgym build boxclose --scale tiny`" in card
    assert f"| D_E (expert) | `{EXPERT_ID}` | 2 |" in card
    assert "| 0 | expert | expert |" in card and "| 2 | random | random |" in card
    assert "<T> stage `fetch`" in card and "good <A>" in card
    assert "Built in" not in card
    assert "Built in 1.5 min (one process, " in render_card(recipe, episodes, "x", seconds=90)
    with_workers = render_card(recipe, episodes, "x", seconds=90, workers=2)
    assert "Built in 1.5 min (2 collecting processes, " in with_workers
    assert json.loads(json.dumps(recipe.to_dict())) == recipe.to_dict()


def test_relative_root_is_accepted(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ids, _ = build(tiny(), root="relative/minari", progress=False)
    assert (tmp_path / "relative" / "minari" / ids["general"] / "data").is_dir()


def test_relabelling_a_stored_dataset_reproduces_its_labels(minari_root):
    from lcgym.core.templates import Style
    from lcgym.data.relabel import relabel

    build(tiny(), progress=False)
    episodes = load_episodes(GENERAL_ID)
    assert relabel("boxclose", episodes) == [e.labels for e in episodes]
    only_a = relabel("boxclose", episodes[:1], Style.make("A"))[0]
    assert all(text.startswith("The action is") for text in only_a)


def test_relabel_dataset_writes_a_new_dataset_with_the_other_labels(minari_root):
    from lcgym.data import relabel_dataset

    build(tiny(), progress=False)
    target = "lcgym/boxclose/general-ta-v0"
    assert relabel_dataset(GENERAL_ID, target, components="TA") == target
    source, relabelled = load_episodes(GENERAL_ID), load_episodes(target)
    assert len(relabelled) == len(source)
    for a, b in zip(source, relabelled, strict=True):
        np.testing.assert_array_equal(a.observations, b.observations)
        np.testing.assert_array_equal(a.actions, b.actions)
        np.testing.assert_array_equal(a.codes, b.codes)  # the structure does not depend on style
        np.testing.assert_array_equal(a.infos["critique_reward"], b.infos["critique_reward"])
        assert a.seed == b.seed and a.behaviour == b.behaviour
        assert b.infos["critique"][0] == ""
        assert all(". " in t and "move" not in t for t in b.labels)  # T + A, no <M>
        assert b.labels[0].split(". ")[0] == a.labels[0].split(". ")[0]  # same first draw
    dataset = minari.load_dataset(target)
    meta = dataset.storage.metadata
    original = minari.load_dataset(GENERAL_ID).storage.metadata
    assert meta["lcgym"]["labels"] == {"components": "TA", "verbose": False}
    assert meta["lcgym"]["relabelled_from"] == GENERAL_ID
    assert original["lcgym"]["labels"] == {"components": "TAM", "verbose": False}
    for key in ("recipe", "behaviours", "heads", "task", "seeds"):
        assert meta["lcgym"][key] == original["lcgym"][key]
    assert meta["author"] == original["author"] and meta["requirements"] == original["requirements"]
    assert meta["description"].startswith(original["description"])
    # the recovered env labels with the same configuration
    env = dataset.recover_environment()
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(info["expert_action"])
    assert info["critique"] and "move" not in info["critique"]
    assert not list(minari_root.glob(".lcgym-staging-*"))
    # the same source relabelled exactly reproduces it; existing targets are not overwritten
    relabel_dataset(GENERAL_ID, "lcgym/boxclose/general-copy-v0")
    copy = load_episodes("lcgym/boxclose/general-copy-v0")
    assert [e.labels for e in copy] == [e.labels for e in source]
    with pytest.raises(FileExistsError):
        relabel_dataset(GENERAL_ID, target)
    with pytest.raises(ValueError, match="subset of 'TAM'"):
        relabel_dataset(GENERAL_ID, "lcgym/boxclose/general-x-v0", components="X")


def test_a_killed_write_leaves_staging_that_the_next_write_removes(minari_root):
    stale = minari_root / f"{collect_module.STAGING_PREFIX}killed"
    (stale / "lcgym").mkdir(parents=True)
    build(tiny(), progress=False)
    assert not stale.exists() and not list(minari_root.glob(".lcgym-staging-*"))


def test_a_second_build_of_the_same_datasets_refuses_while_the_first_runs(minari_root):
    import multiprocessing

    lock = minari_root / collect_module.LOCKS / "build-boxclose.lock"
    ready, release = multiprocessing.Event(), multiprocessing.Event()

    def hold():
        with collect_module.file_lock(lock, blocking=False, what="test"):
            ready.set()
            release.wait(60)

    holder = multiprocessing.get_context("fork").Process(target=hold)
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(FileExistsError, match=rf"a build of boxclose .* \(pid {holder.pid},"):
            build(tiny(), progress=False)
        assert not (minari_root / GENERAL_ID).exists()
    finally:
        release.set()
        holder.join(60)
    build(tiny(), progress=False)  # the lock went with its process
    assert (minari_root / GENERAL_ID).exists()


def test_a_successes_only_d_e_drops_failed_expert_episodes_and_resumes_the_seeds(
    minari_root, monkeypatch
):
    from dataclasses import replace

    recipe = replace(tiny(), expert_successes_only=True)
    original = collect_module.collect_episode

    def every_other_fails(env, behaviour, behaviour_id, seed, rng):
        episode = original(env, behaviour, behaviour_id, seed, rng)
        if behaviour_id == 0 and seed % 2 == 0:  # the expert fails on even seeds
            episode.infos["success"] = np.zeros_like(episode.infos["success"])
        return episode

    monkeypatch.setattr(collect_module, "collect_episode", every_other_fails)
    (minari_root / "cache").mkdir()
    episodes = collect_module.collect(recipe, cache_dir=minari_root / "cache", progress=False)
    expert = [e for e in episodes if e.is_expert]
    assert [e.seed for e in expert] == [1, 3] and all(e.success for e in expert)
    assert min(e.seed for e in episodes if not e.is_expert) == 4  # no seed is used twice
    again = collect_module.collect(recipe, cache_dir=minari_root / "cache", progress=False)
    assert [e.seed for e in again] == [e.seed for e in episodes]  # resumed from the cache
    card = render_card(recipe, episodes, "x")
    assert "only the expert's successful episodes: 2 of 4 attempts (50.0% success)" in card
    assert "expert_successes_only" not in json.dumps(tiny().to_dict())
    assert recipe.to_dict()["expert_successes_only"] is True


@pytest.mark.parametrize("task", ["boxclose", "maze"])
def test_workers_collect_the_serial_build_episode_for_episode(task):
    from dataclasses import replace

    recipe = replace(tiny(task), expert_successes_only=True)
    serial = collect_module.collect(recipe, progress=False)
    parallel = collect_module.collect(recipe, progress=False, workers=2)
    assert [(e.seed, e.behaviour) for e in parallel] == [(e.seed, e.behaviour) for e in serial]
    for a, b in zip(serial, parallel, strict=True):
        for name in ("observations", "actions", "rewards", "terminations", "truncations"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
        assert a.infos.keys() == b.infos.keys()
        for key, value in a.infos.items():
            np.testing.assert_array_equal(value, b.infos[key])


def test_build_refuses_fewer_than_one_worker(minari_root):
    with pytest.raises(ValueError, match="workers must be at least 1, got 0"):
        build(tiny(), progress=False, workers=0)
    assert not (minari_root / ".lcgym-cache").exists()
