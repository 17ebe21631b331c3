"""Label quality: the ranking check on fixed tables, a broken labeler, cards, bad arguments."""

from __future__ import annotations

import dataclasses

import pytest

from lcgym.cli import main
from lcgym.core.task import LabelRule, TransitionLabeler, get_task
from lcgym.data.behaviours import Behaviour
from lcgym.data.label_quality import (
    BEGIN,
    END,
    EPISODES,
    BehaviourQuality,
    LabelQuality,
    behaviours,
    label_quality,
    refresh_command,
    render_section,
    replace_section,
)


def table(shares: dict[str, list[float]]) -> LabelQuality:
    """A LabelQuality of expert, noisy 0.1 / 0.3, random with the given good shares per rule."""
    rows = tuple(
        BehaviourQuality(b, 4, 100, 0.5, {rule: s[k] for rule, s in shares.items()})
        for k, b in enumerate(behaviours((0.1, 0.3)))
    )
    return LabelQuality("maze", tuple(shares), rows, episodes=4, seed_offset=10**9)


def test_ranked_needs_every_gap_at_least_the_margin():
    quality = table({"paper": [1.0, 0.9, 0.5, 0.4], "strict": [1.0, 0.8, 0.5, 0.1]})
    assert quality.ranked(0.09, "paper") and not quality.ranked(0.11, "paper")
    assert quality.ranked(0.11)  # the last rule by default
    assert quality.failures(0.11, "paper") == [
        "expert 100.0% vs noisy-0.10 90.0% (gap +10.0 < 11.0 points)",
        "noisy-0.30 50.0% vs random 40.0% (gap +10.0 < 11.0 points)",
    ]
    assert [round(g, 2) for *_, g in quality.gaps("strict")] == [0.2, 0.3, 0.4]


def test_an_inverted_or_tied_pair_fails():
    assert not table({"paper": [1.0, 0.8, 0.85, 0.1]}).ranked(0.0 + 1e-9)
    assert not table({"paper": [1.0, 1.0, 0.5, 0.1]}).ranked(0.01)


def test_markdown_has_a_row_per_behaviour_and_a_column_per_rule():
    text = table({"paper": [1.0, 0.9, 0.5, 0.1], "strict": [1.0, 0.8, 0.4, 0.0]}).to_markdown()
    lines = text.splitlines()
    assert lines[0] == (
        "| behaviour | good <A> `paper` | good <A> `strict` | success | episodes | steps |"
    )
    assert [line.split(" | ")[0] for line in lines[2:]] == [
        "| expert",
        "| noisy-0.10",
        "| noisy-0.30",
        "| random",
    ]
    assert lines[3] == "| noisy-0.10 | 90.0% | 80.0% | 50.0% | 4 | 100 |"


class AllGood(TransitionLabeler):
    """A broken labeler: every action is good."""

    schema = get_task("maze").schema

    def stage(self, t):
        return 0

    def optimal(self, t):
        return True

    def guidance(self, t):
        return []


@pytest.fixture
def maze():
    pytest.importorskip("gymnasium_robotics")
    task = get_task("maze")
    broken = LabelRule("all-good", AllGood, "labels every action good (test only)")
    return dataclasses.replace(task, label_rules=(*task.label_rules, broken))


def test_paper_rule_ranks_and_a_labeler_calling_everything_good_does_not(maze):
    quality = label_quality(maze, noises=(0.3,), episodes=2, max_steps=40)
    assert quality.rules == (*get_task("maze").rule_names, "all-good")
    assert quality.ranked(0.05, "paper"), quality.failures(0.05, "paper")
    assert not quality.ranked(0.05, "all-good")
    assert all(row.good["all-good"] == 1.0 for row in quality.rows)
    assert all(0 < row.steps <= 80 for row in quality.rows)  # truncated at 40 steps
    again = label_quality(maze, rules=("paper",), noises=(0.3,), episodes=2, max_steps=40)
    assert again.rows[1].good["paper"] == quality.rows[1].good["paper"]  # seeded
    other = label_quality(
        maze, rules=("paper",), noises=(0.3,), episodes=2, max_steps=40, seed_offset=5
    )
    assert other.rows[1].good["paper"] != quality.rows[1].good["paper"]


def test_card_section_is_inserted_then_replaced():
    quality = table({"paper": [1.0, 0.9, 0.5, 0.1]})
    section = render_section(quality, "datasets/maze.md")
    assert "`lcgym label-quality maze --episodes 4 --noises 0.1,0.3 --card datasets/maze.md`" in (
        section
    )
    assert "4 episodes per behaviour on held-out seeds" in section and ": holds." in section
    card = "# lcgym Maze datasets\n\n## Label statistics\n\nx\n\n## Sample labels\n\n- y\n"
    inserted = replace_section(card, section)
    assert inserted.index(BEGIN) < inserted.index("## Sample labels")
    assert inserted.startswith(card.split("## Sample labels")[0])
    worse = render_section(table({"paper": [1.0, 1.0, 0.5, 0.1]}), "datasets/maze.md")
    replaced = replace_section(inserted, worse)
    assert replaced.count(BEGIN) == 1 and "does not hold (expert 100.0% vs noisy-0.10" in replaced
    assert replaced.endswith("## Sample labels\n\n- y\n")
    assert replace_section("# card\n", section) == "# card\n\n" + section
    with pytest.raises(ValueError, match="only one of the markers"):
        replace_section(card + BEGIN, section)
    assert END in replaced


def test_refresh_command_states_only_non_default_settings():
    rows = tuple(BehaviourQuality(b, EPISODES, 1, 0.0, {"paper": 0.0}) for b in behaviours())
    default = LabelQuality("maze", ("paper",), rows, episodes=EPISODES, seed_offset=10**9)
    assert refresh_command(default) == "lcgym label-quality maze"
    truncated = dataclasses.replace(default, max_steps=5)
    with pytest.raises(ValueError, match="full episodes"):
        render_section(truncated)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"episodes": 0}, "episodes >= 1, got 0"),
        ({"max_steps": 0}, "max_steps >= 1 or None, got 0"),
        ({"noises": (0.1, -0.1)}, "distinct and > 0"),
        ({"noises": (0.1, 0.1)}, "distinct and > 0"),
        ({"rules": ("nope",)}, "has no label rule 'nope'; its rules: paper"),
        ({"rules": ()}, "at least one label rule"),
    ],
)
def test_bad_arguments_give_one_line(kwargs, message):
    with pytest.raises(ValueError, match=message) as caught:
        label_quality("maze", **kwargs)
    assert "\n" not in str(caught.value)


def test_unmeasured_rule_is_named():
    with pytest.raises(ValueError, match="rule 'strict' was not measured; measured: paper"):
        table({"paper": [1.0, 0.9, 0.5, 0.1]}).gaps("strict")


def test_behaviours_sort_noises_and_name_them_as_the_recipes():
    assert [b.name for b in behaviours((0.3, 0.05))] == [
        "expert",
        "noisy-0.05",
        "noisy-0.30",
        "random",
    ]
    assert behaviours(())[1] == Behaviour("random", "random")


def test_cli_prints_the_table_and_rewrites_only_the_cards_section(maze, tmp_path, capsys):
    card = tmp_path / "maze.md"
    card.write_text("# lcgym Maze datasets\n\n## Sample labels\n\n- y\n")
    argv = ["label-quality", "maze", "--episodes", "1", "--noises", "0.3", "--card", str(card)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "| noisy-0.30 |" in out and f"wrote the label-quality section of {card}" in out
    text = card.read_text()
    assert text.startswith("# lcgym Maze datasets\n\n" + BEGIN) and text.endswith("- y\n")
    assert f"--episodes 1 --noises 0.3 --card {card}`" in text
    assert main(argv) == 0 and card.read_text() == text  # seeded: the same section again


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--noises", "a"], "--noises 'a': give numbers"),
        (["--episodes", "0"], "episodes >= 1, got 0"),
        (["--card", "missing.md"], "--card missing.md: no such card"),
        (["--rules", "strict"], "has no label rule 'strict'"),
    ],
)
def test_cli_bad_input_is_one_line(argv, message, capsys):
    with pytest.raises(SystemExit) as caught:
        main(["label-quality", "maze", *argv])
    err = capsys.readouterr().err
    assert caught.value.code == 2 and message in err and err.count("\n") == 1
