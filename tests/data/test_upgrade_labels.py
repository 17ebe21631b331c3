"""scripts/upgrade_labels.py: an older version's episodes relabelled equal a fresh build."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from lcgym.core.task import get_task
from lcgym.data import build, load_recipe
from lcgym.data.verify import CHECKSUM_KEY, read_episodes

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "upgrade_labels.py"
SCALE = 0.002  # boxclose: 1 expert episode, a few hundred steps of mixture


def _script():
    spec = importlib.util.spec_from_file_location("upgrade_labels", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _checksum(root: Path, dataset_id: str) -> str:
    return read_episodes(dataset_id, root)[0].storage.metadata["lcgym"][CHECKSUM_KEY]


def test_relabelled_episodes_equal_a_fresh_build_and_the_card_says_so(tmp_path, monkeypatch):
    task = get_task("boxclose")
    labeler = type(task.make_labeler())
    recipe = load_recipe("boxclose").scaled(SCALE)
    stale, fresh, upgraded = tmp_path / "stale", tmp_path / "fresh", tmp_path / "upgraded"
    with monkeypatch.context() as patch:  # a build whose <A> rule was wrong: all bad
        patch.setattr(labeler, "optimal", lambda self, t: False)
        build(recipe, root=stale, progress=False)
    build(recipe, root=fresh, progress=False)
    version = task.dataset_version
    ids, card = _script().upgrade("boxclose", version, stale, upgraded, "c.md", SCALE)
    for kind, dataset_id in ids.items():
        sums = [_checksum(root, dataset_id) for root in (upgraded, fresh, stale)]
        assert sums[0] == sums[1] != sums[2], kind
    assert f"--scale {SCALE:g} --root {upgraded} --quiet --card c.md" in card
    assert f"The episodes of `{task.dataset_id('general')}` relabelled" in card
    with pytest.raises(ValueError, match="already the current version"):
        _script().upgrade("boxclose", version, fresh, fresh, scale=SCALE)
    with pytest.raises(ValueError, match="another recipe"):
        _script().upgrade("boxclose", version, fresh, tmp_path / "x")  # full-size recipe


def test_bad_input_is_one_error_line_and_exit_code_2(tmp_path):
    done = subprocess.run(
        [sys.executable, str(SCRIPT), "nosuchtask", "--from-version", "0", "--root", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and "nosuchtask" in done.stderr


def test_versions_before_new_episodes_are_refused_not_relabelled(tmp_path):
    task = get_task("sweep")
    assert task.episodes_version == task.dataset_version == 2  # the expert's clipped action
    with pytest.raises(ValueError, match=r"other episodes than -v2 .* `lcgym build sweep`"):
        _script().upgrade("sweep", 1, tmp_path, tmp_path / "out")
