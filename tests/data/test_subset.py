"""``lcgym subset``: the episodes of chosen behaviours of a dataset, lcgym's metadata kept."""

import minari
import pytest

from lcgym.cli import main
from lcgym.data import build
from lcgym.data.subset import subset_dataset, tagged_id
from lcgym.data.verify import CHECKSUM_KEY, read_episodes
from tests.data.test_collect import GENERAL_ID, tiny


def test_a_subset_keeps_the_chosen_behaviours_episodes_in_order_and_says_where_from(
    minari_root, capsys
):
    build(tiny(), root=minari_root, progress=False)
    _, source, checksum = read_episodes(GENERAL_ID, minari_root)
    names = minari.load_dataset(GENERAL_ID).storage.metadata["lcgym"]["behaviours"]
    keep = [names[0], names[-1]]
    argv = ["subset", GENERAL_ID, "--behaviours", ",".join(keep), "--tag", "ends"]
    assert main([*argv, "--root", str(minari_root)]) == 0
    target = tagged_id(GENERAL_ID, "ends")
    assert f"wrote {target}" in capsys.readouterr().out
    dataset, episodes, written = read_episodes(target, minari_root)  # verified on load
    block = dataset.storage.metadata["lcgym"]
    wanted = [e for e in source if names[e.behaviour] in keep]
    assert 0 < len(episodes) == len(wanted) < len(source)
    assert [(e.seed, e.behaviour, e.steps) for e in episodes] == [
        (e.seed, e.behaviour, e.steps) for e in wanted
    ]
    assert [e.is_expert for e in episodes] == [e.is_expert for e in wanted]
    assert block["behaviours"] == names and block["kept_behaviours"] == keep
    assert (block["kind"], block["source"], block["source_content_sha256"]) == (
        "subset",
        GENERAL_ID,
        checksum,
    )
    assert block[CHECKSUM_KEY] == written and block["episodes"] == len(episodes)


def test_tags_go_before_the_version():
    assert tagged_id("lcgym/boxclose/general-v2", "coarse") == "lcgym/boxclose/general-coarse-v2"
    for bad in ("", "a b", "x/y"):
        with pytest.raises(ValueError, match="tag"):
            tagged_id("lcgym/boxclose/general-v2", bad)
    with pytest.raises(ValueError, match="-v<N>"):
        tagged_id("lcgym/boxclose/general", "coarse")


def test_bad_input_is_one_line_and_exit_code_2(minari_root, capsys):
    build(tiny(), root=minari_root, progress=False)
    root = ["--root", str(minari_root)]
    cases = [
        (["subset", GENERAL_ID, "--behaviours", "expert,nosuch", "--tag", "x"], "nosuch"),
        (["subset", GENERAL_ID, "--behaviours", ",", "--tag", "x"], "(none)"),
        (["subset", GENERAL_ID, "--behaviours", "expert", "--tag", "a b"], "tag"),
        (["subset", GENERAL_ID, "--behaviours", "expert", "--to", GENERAL_ID], "must differ"),
        (["subset", "lcgym/boxclose/nosuch-v2", "--behaviours", "expert", "--tag", "x"], "no "),
    ]
    for argv, message in cases:
        with pytest.raises(SystemExit) as exit_info:
            main([*argv, *root])
        err = capsys.readouterr().err
        assert exit_info.value.code == 2 and message in err and len(err.strip().splitlines()) == 1
    subset_dataset(GENERAL_ID, ["expert"], tagged_id(GENERAL_ID, "x"), minari_root)
    with pytest.raises(SystemExit) as exit_info:
        main(["subset", GENERAL_ID, "--behaviours", "expert", "--tag", "x", *root])
    assert exit_info.value.code == 2 and "already exists" in capsys.readouterr().err
