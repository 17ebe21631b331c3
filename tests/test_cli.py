import pytest

from lcgym.cli import DEFAULT_ROOT, main, resolve_root
from lcgym.core.task import get_task

SWEEP_GENERAL = get_task("sweep").dataset_id("general")

RECIPE = """
task = "sweep"
seed = 4
expert_episodes = 1
[[mixture]]
name = "random"
kind = "random"
steps = 5
"""


def _exit_code(argv, capsys):
    """Run ``lcgym argv`` expecting bad input: (exit code, stderr)."""
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    return exit_info.value.code, capsys.readouterr().err


@pytest.fixture
def tiny_sweep(tmp_path, minari_root):
    recipe = tmp_path / "tiny.toml"
    recipe.write_text(RECIPE)
    assert main(["build", "--task", "sweep", "--recipe", str(recipe), "--quiet"]) == 0
    return recipe


def test_root_default_rule(monkeypatch, tmp_path):
    """The default is Minari's own folder, so plain ``minari.load_dataset`` finds a build."""
    import os

    from minari.storage import get_dataset_path

    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert resolve_root(None) == os.path.expanduser(DEFAULT_ROOT) == str(get_dataset_path())
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    assert resolve_root(None) == str(tmp_path)
    assert resolve_root("elsewhere") == "elsewhere"


def test_list_shows_the_registered_tasks(capsys, minari_root):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "lcgym/Sweep-v0" in out and "lcgym/BoxClose-v0" in out


def test_build_and_show_a_recipe_file(tmp_path, capsys, minari_root):
    recipe = tmp_path / "tiny.toml"
    recipe.write_text(RECIPE)
    card = tmp_path / "card.md"
    assert main(["build", "sweep", "--recipe", str(recipe), "--quiet", "--card", str(card)]) == 0
    assert SWEEP_GENERAL in capsys.readouterr().out
    assert "| 1 | random | random |" in card.read_text()
    assert main(["show", SWEEP_GENERAL, "--labels", "1"]) == 0
    assert "good <A>" in capsys.readouterr().out
    assert main(["list"]) == 0
    assert "expert, general" in capsys.readouterr().out
    code, err = _exit_code(["build", "--task", "sweep", "--recipe", str(recipe), "--quiet"], capsys)
    assert code == 2 and "--overwrite" in err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["build", "hammerr"], "unknown task 'hammerr'"),
        (["build"], "no task given"),
        (["build", "sweep", "--task", "boxclose"], "two tasks given"),
        (["show", "lcgym/nope/general-v0"], "no dataset 'lcgym/nope/general-v0'"),
        (["build", "sweep", "--scale", "nan"], "scale must be a positive finite number"),
        (["build", "sweep", "--scale", "0"], "scale must be a positive finite number"),
        (["build", "sweep", "--workers", "0"], "workers must be at least 1, got 0"),
        (["show", SWEEP_GENERAL, "--labels", "-1"], "--labels must be ≥ 0, got -1"),
        (["list", "--nosuch"], "unrecognized arguments: --nosuch"),
    ],
)
def test_bad_build_and_show_input_is_one_error_line(argv, message, capsys, minari_root):
    code, err = _exit_code(argv, capsys)
    assert code == 2 and message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_relabel_writes_a_new_dataset(tiny_sweep, capsys):
    target = SWEEP_GENERAL.replace("general", "general-TA")
    argv = ["relabel", SWEEP_GENERAL, "--components", "TA", "--verbose"]
    assert main([*argv, "--to", target]) == 0
    assert target in capsys.readouterr().out
    assert main(["show", target, "--labels", "3"]) == 0
    assert "episodes" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--components", "TX", "--to", "lcgym/sweep/x-v0"], "--components 'TX'"),
        (["--to", SWEEP_GENERAL], "is the source dataset"),
    ],
)
def test_bad_relabel_input(argv, message, capsys, minari_root):
    code, err = _exit_code(["relabel", SWEEP_GENERAL, *argv], capsys)
    assert code == 2 and message in err


def test_relabel_needs_a_target(capsys):
    code, err = _exit_code(["relabel", SWEEP_GENERAL], capsys)
    assert code == 2 and "--to" in err


def test_play_prints_every_critique_deterministically(capsys):
    assert main(["play", "--task", "boxclose", "--seed", "3", "--episodes", "2"]) == 0
    first = capsys.readouterr().out
    assert "episode 0 (seed 3)" in first and "episode 1 (seed 4)" in first
    assert "good" in first and first.count("success: ") == 2
    steps = [line for line in first.splitlines() if line.strip().startswith("0  [")]
    assert len(steps) == 2
    assert main(["play", "--task", "boxclose", "--seed", "3", "--episodes", "2"]) == 0
    assert capsys.readouterr().out == first


def test_play_records_a_gif_with_one_captioned_frame_per_recorded_step(tmp_path, capsys):
    from PIL import Image

    gif = tmp_path / "gallery" / "boxclose.gif"
    argv = ["play", "--task", "boxclose", "--seed", "3", "--stride", "2", "--record", str(gif)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    steps = int(out.split("success: ")[1].split(" after ")[1].split()[0])
    with Image.open(gif) as image:
        assert image.n_frames == (steps + 1) // 2  # steps 0, 2, 4, ...
        assert image.width == 320 and image.height > 320 * 0.75  # frame + critique band
    assert f"wrote {gif} ({(steps + 1) // 2} frames)" in out


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["play"], "no task given"),
        (["play", "--task", "hammerr"], "unknown task 'hammerr'"),
        (["play", "--task", "sweep", "--episodes", "0"], "--episodes must be at least 1"),
        (["play", "--model", "no/such/model"], "no saved model there"),
        (["play", "--task", "sweep", "--stride", "0", "--record", "x.gif"], "--stride must be"),
        (["play", "--task", "boxclose", "--seed", "-1"], "--seed must be ≥ 0, got -1"),
    ],
)
def test_bad_play_input(argv, message, capsys):
    code, err = _exit_code(argv, capsys)
    assert code == 2 and message in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_demo_data_only_table(tmp_path, capsys):
    root = tmp_path / "demo"
    argv = ["demo", "--data-only", "--tasks", "sweep", "--scale", "0.001", "--root", str(root)]
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "behaviour" in table and "Sweep" in table and "expert" in table
    assert main(argv) == 0  # its own datasets are reused
    assert capsys.readouterr().out == table


def test_demo_keeps_datasets_of_another_recipe(tiny_sweep, capsys):
    code, err = _exit_code(["demo", "--data-only", "--tasks", "sweep"], capsys)
    assert code == 2 and "--overwrite" in err


def test_listing_and_showing_create_no_folders(tmp_path, capsys):
    root = tmp_path / "absent"
    assert main(["list", "--root", str(root)]) == 0
    code, _ = _exit_code(["show", SWEEP_GENERAL, "--root", str(root)], capsys)
    assert code == 2 and not root.exists()


def test_a_reader_that_leaves_early_gets_no_broken_pipe_error():
    import subprocess
    import sys

    done = subprocess.run(
        f"{sys.executable} -m lcgym.cli list | head -c 10",
        shell=True,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.stdout == "task      " and "Error" not in done.stderr, done.stderr


def test_lcgym_data_is_reachable_after_import_lcgym_without_loading_it_eagerly():
    import subprocess
    import sys

    code = (
        "import sys, lcgym\n"
        "assert 'lcgym.data' not in sys.modules and 'torch' not in sys.modules\n"
        "assert callable(lcgym.data.to_arrays) and 'lcgym.data' in sys.modules\n"
        "assert 'torch' not in sys.modules and 'data' in dir(lcgym)\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_tagged_build_writes_beside_the_untagged_one(tiny_sweep, capsys):
    capsys.readouterr()
    argv = ["build", "--task", "sweep", "--recipe", str(tiny_sweep), "--seed", "5", "--quiet"]
    assert main([*argv, "--tag", "seed5"]) == 0
    assert (
        "wrote lcgym/sweep/expert-seed5-v2, lcgym/sweep/general-seed5-v2" in capsys.readouterr().out
    )
    code, err = _exit_code([*argv, "--tag", "v2"], capsys)
    assert code == 2 and "not a version" in err
