"""``lcgym combine``: the union of episodes, with lcgym's metadata kept."""

import numpy as np
import pytest

from lcgym.cli import main
from lcgym.data import build
from lcgym.data.behaviours import Behaviour
from lcgym.data.recipe import MixtureEntry, Recipe
from lcgym.data.verify import CHECKSUM_KEY, read_episodes
from tests.data.test_collect import EXPERT_ID, GENERAL_ID, tiny


def test_combined_datasets_keep_what_lcgym_reads(tmp_path, capsys):
    build(tiny(), root=tmp_path / "a", progress=False)
    other = Recipe(
        task="boxclose",
        seed=3,
        expert_episodes=1,
        mixture=(MixtureEntry(Behaviour("epsilon-0.5", "epsilon", epsilon=0.5), steps=15),),
    )
    build(other, root=tmp_path / "b", progress=False)
    root = tmp_path / "a"
    # the second build's general dataset, under another id in the same root
    (root / "lcgym/boxclose/other-v2").parent.mkdir(parents=True, exist_ok=True)
    (tmp_path / "b" / GENERAL_ID).rename(root / "lcgym/boxclose/other-v2")
    target = "lcgym/boxclose/combined-v2"
    argv = ["combine", GENERAL_ID, "lcgym/boxclose/other-v2", "--to", target, "--root", str(root)]
    assert main(argv) == 0
    dataset, episodes, checksum = read_episodes(target, root)
    meta = dataset.storage.metadata["lcgym"]
    _, first, _ = read_episodes(GENERAL_ID, root)
    _, second, _ = read_episodes("lcgym/boxclose/other-v2", root)
    assert len(episodes) == len(first) + len(second) and meta[CHECKSUM_KEY] == checksum
    assert meta["task"] == "boxclose" and meta["behaviours"][:3] == [
        "expert",
        "noisy-0.05",
        "random",
    ]
    assert meta["behaviours"][3] == "epsilon-0.5"
    # behaviour ids remapped into the combined table: the second build's epsilon episodes
    assert {meta["behaviours"][e.behaviour] for e in episodes[len(first) :]} == {
        "expert",
        "epsilon-0.5",
    }
    assert all(np.all(e.infos["behaviour"] == e.behaviour) for e in episodes)
    assert main(["show", target, "--root", str(root), "--labels", "0"]) == 0
    assert "good <A>" in capsys.readouterr().out
    assert dataset.storage.metadata["ref_max_score"] is not None
    with pytest.raises(SystemExit) as exit_info:
        main(["combine", EXPERT_ID, "--to", "lcgym/boxclose/x-v2", "--root", str(root)])
    assert exit_info.value.code == 2 and "at least two" in capsys.readouterr().err
