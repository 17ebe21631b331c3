"""Pseudo-expert partitions: runs of ≥ N good <A> steps of a D_G as a dataset of their own."""

import minari
import numpy as np
import pytest

from lcgym.cli import main
from lcgym.core.task import get_task
from lcgym.data import (
    Episode,
    behaviour_composition,
    build,
    positive_runs,
    pseudo_expert_dataset,
    pseudo_expert_id,
    pseudo_expert_partition,
)
from lcgym.data.pseudo_expert import Run, cut, stream_runs
from lcgym.data.verify import CHECKSUM_KEY, content_checksum, read_episodes
from tests.data.test_collect import GENERAL_ID, tiny

TASK = get_task("boxclose")


def episode(good: list[int], expert: bool, seed: int = 0) -> Episode:
    """A hand-made BoxClose episode whose transitions have these <A> flags."""
    steps, heads = len(good), len(TASK.schema.heads)
    codes = np.zeros((steps + 1, heads), dtype=np.int64)
    codes[0], codes[1:, 1] = -1, good
    return Episode(
        seed=seed,
        behaviour=0 if expert else 1,
        observations=np.arange(steps + 1, dtype=np.float64)[:, None].repeat(TASK.obs_dim, 1),
        actions=np.zeros((steps, TASK.act_dim), dtype=np.float32),
        rewards=np.arange(steps, dtype=np.float64),
        terminations=np.zeros(steps, dtype=bool),
        truncations=np.eye(1, steps, steps - 1, dtype=bool)[0],
        infos={
            "critique": ["", *(f"step {t}" for t in range(steps))],
            "critique_codes": codes,
            "critique_reward": np.arange(steps + 1, dtype=np.float64),
            "expert_action": np.zeros((steps + 1, TASK.act_dim), dtype=np.float32),
            "success": np.zeros(steps + 1, dtype=bool),
            "behaviour": np.full(steps + 1, 0 if expert else 1, dtype=np.int64),
            "is_expert": np.full(steps + 1, expert),
        },
    )


def test_runs_of_lengths_1_2_5_with_n_2_keep_exactly_the_runs_of_2_and_5():
    good = [1, 0, 1, 1, 0, 0, 1, 1, 1, 1, 1, 0]
    assert positive_runs(good, 2) == [(2, 2), (6, 5)]
    assert positive_runs(good, 1) == [(0, 1), (2, 2), (6, 5)]
    assert positive_runs(good, 6) == [] and positive_runs([1, 1, 1], 3) == [(0, 3)]
    for n in (0, -1, 2.5):
        with pytest.raises(ValueError, match="N"):
            positive_runs(good, n)


def test_expert_accuracy_is_the_share_of_kept_steps_from_expert_episodes():
    episodes = [
        episode([1, 1, 1], expert=True),
        episode([1, 0, 1, 1, 0, 0, 1, 1, 1, 1, 1, 0], expert=False, seed=1),
    ]
    kept, runs, stats = pseudo_expert_partition("boxclose", episodes, 2)
    assert [(r.episode, r.offset, r.length) for r in runs] == [(0, 0, 3), (1, 2, 2), (1, 6, 5)]
    assert (stats.kept_steps, stats.kept_expert_steps, stats.runs) == (10, 3, 3)
    assert stats.expert_accuracy == pytest.approx(3 / 10)
    assert stats.base_rate == pytest.approx(3 / 15)
    assert pseudo_expert_partition("boxclose", episodes, 1)[2].expert_accuracy == 3 / 11
    assert pseudo_expert_partition("boxclose", episodes, 4)[2].expert_accuracy == 0.0
    # a kept run: its own steps, a reset's label fields at index 0, truncated at its end
    run = kept[2]
    assert run.steps == 5 and run.labels == [f"step {t}" for t in range(6, 11)]
    np.testing.assert_array_equal(run.observations[:, 0], np.arange(6, 12))
    np.testing.assert_array_equal(run.rewards, np.arange(6, 11))
    assert run.infos["critique"][0] == "" and run.infos["critique_codes"][0].tolist() == [-1] * 6
    assert run.truncations.tolist() == [False] * 4 + [True] and not run.terminations.any()
    assert run.seed == 1 and not run.is_expert
    np.testing.assert_array_equal(cut(episodes[0], 0, 3).actions, episodes[0].actions)


def test_stream_runs_go_on_across_episode_ends_and_are_cut_into_one_piece_per_episode():
    flags = [[1, 1, 0, 1, 1], [1, 1, 1], [0, 1], [1, 1, 0]]
    good = [np.array(f, dtype=bool) for f in flags]
    # the stream 1 1 0 [1 1 | 1 1 1 | 0] [1 | 1 1] 0: runs of 5 and 3 reach over episode ends
    assert stream_runs(good, 3) == [Run(0, 3, 2), Run(1, 0, 3), Run(2, 1, 1), Run(3, 0, 2)]
    assert stream_runs(good, 4) == [Run(0, 3, 2), Run(1, 0, 3)]
    assert stream_runs(good, 2)[0] == Run(0, 0, 2) and stream_runs(good, 6) == []
    episodes = [episode(f, expert=i == 1, seed=i) for i, f in enumerate(flags)]
    kept, runs, stats = pseudo_expert_partition("boxclose", episodes, 4, span="stream")
    assert runs == stream_runs(good, 4) and [e.steps for e in kept] == [2, 3]
    assert (stats.kept_steps, stats.kept_expert_steps, stats.runs) == (5, 3, 2)
    # within episodes no run of 4 exists; pieces keep their source's seed and end truncated
    assert pseudo_expert_partition("boxclose", episodes, 4)[2].kept_steps == 0
    assert [e.seed for e in kept] == [0, 1] and kept[0].truncations.tolist() == [False, True]
    with pytest.raises(ValueError, match="span must be one of episode, stream"):
        pseudo_expert_partition("boxclose", episodes, 2, span="bogus")


def test_behaviour_composition_counts_kept_steps_runs_and_runs_from_successes():
    won = episode([1, 1, 0, 1, 1, 1], expert=False, seed=2)
    won.infos["success"][-1] = True
    episodes = [episode([1, 1, 1], expert=True), episode([1, 1, 0, 0], expert=False, seed=1), won]
    _, runs, _ = pseudo_expert_partition("boxclose", episodes, 2)
    assert behaviour_composition(episodes, runs) == {0: (3, 1, 0), 1: (7, 3, 2)}
    _, runs, _ = pseudo_expert_partition("boxclose", episodes, 3)
    assert behaviour_composition(episodes, runs) == {0: (3, 1, 0), 1: (3, 1, 1)}
    assert behaviour_composition(episodes, []) == {0: (0, 0, 0), 1: (0, 0, 0)}


def test_default_ids_name_n_where_the_source_says_general():
    assert pseudo_expert_id("lcgym/boxclose/general-v2", 5) == "lcgym/boxclose/pseudo-expert-n5-v2"
    assert (
        pseudo_expert_id("lcgym/sweep/general-seed1-v2", 2)
        == "lcgym/sweep/pseudo-expert-n2-seed1-v2"
    )
    assert (
        pseudo_expert_id("lcgym/sweep/combined-v2", 3) == "lcgym/sweep/pseudo-expert-n3-combined-v2"
    )
    assert (
        pseudo_expert_id("lcgym/boxclose/general-coarse-v2", 2, span="stream")
        == "lcgym/boxclose/pseudo-expert-stream-n2-coarse-v2"
    )


def test_the_written_partition_loads_with_its_rule_source_and_expert_accuracy(minari_root, capsys):
    build(tiny(), root=minari_root, progress=False)
    _, source, checksum = read_episodes(GENERAL_ID, minari_root)
    card = minari_root / "card.md"
    argv = ["pseudo-expert", GENERAL_ID, "--n", "2", "--root", str(minari_root)]
    assert main([*argv, "--card", str(card)]) == 0
    target = pseudo_expert_id(GENERAL_ID, 2)
    assert f"wrote {target}" in capsys.readouterr().out
    dataset = minari.load_dataset(target)
    block = dataset.storage.metadata["lcgym"]
    kept, runs, stats = pseudo_expert_partition("boxclose", source, 2)
    assert (block["kind"], block["n"], block["source"]) == ("pseudo-expert", 2, GENERAL_ID)
    assert block["source_content_sha256"] == checksum and "N long" in block["rule"]
    assert block["partition"] == stats.to_dict() and block["task"] == "boxclose"
    _, episodes, written = read_episodes(target, minari_root)  # verified against its checksum
    assert written == block[CHECKSUM_KEY] == content_checksum(kept)
    assert dataset.total_episodes == len(runs) and dataset.total_steps == stats.kept_steps
    positions = dataset.storage.get_episode_metadata(range(len(runs)))
    assert [(int(m["source_episode"]), int(m["source_offset"])) for m in positions] == [
        (r.episode, r.offset) for r in runs
    ]
    text = card.read_text()
    assert f"{100 * stats.expert_accuracy:.1f}%" in text and "base rate" in text
    assert "expert accuracy" in dataset.storage.metadata["description"]
    assert all(e.infos["critique_codes"][1:, 1].min() == 1 for e in episodes)  # all good <A>
    assert block["span"] == "episode"
    argv = ["pseudo-expert", GENERAL_ID, "--n", "2", "--span", "stream", "--root", str(minari_root)]
    assert main(argv) == 0
    stream = minari.load_dataset(pseudo_expert_id(GENERAL_ID, 2, "stream")).storage.metadata
    _, _, stats = pseudo_expert_partition("boxclose", source, 2, span="stream")
    assert stream["lcgym"]["span"] == "stream" and "crosses episode ends" in stream["lcgym"]["rule"]
    assert stream["lcgym"]["partition"] == stats.to_dict()


def test_bad_input_is_one_line_and_exit_code_2(minari_root, capsys):
    build(tiny(), root=minari_root, progress=False)
    root = ["--root", str(minari_root)]
    cases = [
        (["pseudo-expert", "lcgym/boxclose/nosuch-v2", "--n", "2"], "no dataset"),
        (["pseudo-expert", GENERAL_ID, "--n", "0"], "must be a whole number ≥ 1"),
        (["pseudo-expert", GENERAL_ID, "--n", "1000"], "no step of"),
        (["pseudo-expert", GENERAL_ID, "--n", "2", "--to", GENERAL_ID], "must differ"),
        (["pseudo-expert", GENERAL_ID, "--n", "2", "--span", "runs"], "span must be one of"),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, *root])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
    pseudo_expert_dataset(GENERAL_ID, 3, root=minari_root)
    with pytest.raises(SystemExit) as exit_info:
        main(["pseudo-expert", GENERAL_ID, "--n", "3", *root])
    assert exit_info.value.code == 2 and "already exists" in capsys.readouterr().err
