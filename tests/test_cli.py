import pytest

from lcgym.cli import main

RECIPE = """
task = "sweep"
seed = 4
expert_episodes = 1
[[mixture]]
name = "random"
kind = "random"
steps = 5
"""


def test_list_shows_the_registered_tasks(capsys, minari_root):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "lcgym/Sweep-v0" in out and "lcgym/BoxClose-v0" in out


def test_build_and_show_a_recipe_file(tmp_path, capsys, minari_root):
    recipe = tmp_path / "tiny.toml"
    recipe.write_text(RECIPE)
    card = tmp_path / "card.md"
    assert main(["build", "sweep", "--recipe", str(recipe), "--quiet", "--card", str(card)]) == 0
    assert "lcgym/sweep/general-v0" in capsys.readouterr().out
    assert "| 1 | random | random |" in card.read_text()
    assert main(["show", "lcgym/sweep/general-v0", "--labels", "1"]) == 0
    assert "good <A>" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        main(["build", "sweep", "--recipe", str(recipe), "--quiet"])
    assert exit_info.value.code == 2
    assert "--overwrite" in capsys.readouterr().err


def test_unknown_task_is_a_clear_cli_error(capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["build", "hammerr"])
    assert exit_info.value.code == 2
    assert "unknown task 'hammerr'" in capsys.readouterr().err
