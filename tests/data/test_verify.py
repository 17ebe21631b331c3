"""Dataset integrity: the build's content checksum, checked on every load."""

import json

import h5py
import pytest

from lcgym.cli import main
from lcgym.data import build
from lcgym.data.verify import CHECKSUM_KEY, DatasetError, content_checksum, read_episodes
from lcgym_algos.data import load_task_data
from tests.data.test_collect import GENERAL_ID, tiny


def _files(root):
    data = root / GENERAL_ID / "data"
    return data / "main_data.hdf5", data / "metadata.json"


def test_the_build_records_a_content_checksum_that_ignores_metadata(tmp_path):
    _, episodes = build(tiny(), root=tmp_path, progress=False)
    _, meta_file = _files(tmp_path)
    meta = json.loads(meta_file.read_text())
    assert meta["lcgym"][CHECKSUM_KEY] == content_checksum(episodes)
    _, read, checksum = read_episodes(GENERAL_ID, tmp_path)
    assert checksum == meta["lcgym"][CHECKSUM_KEY] and len(read) == len(episodes)
    # metadata written by another version of the code: same content, same checksum
    meta["lcgym"]["version"], meta["description"] = "9.9", "rewritten"
    meta_file.write_text(json.dumps(meta))
    assert read_episodes(GENERAL_ID, tmp_path)[2] == checksum
    other = build(tiny(seed=1), root=tmp_path / "b", progress=False)[1]
    assert content_checksum(other) != checksum


def test_a_truncated_file_names_itself_and_the_rebuild(tmp_path, capsys):
    build(tiny(), root=tmp_path, progress=False)
    hdf5, _ = _files(tmp_path)
    hdf5.write_bytes(hdf5.read_bytes()[: hdf5.stat().st_size // 2])
    with pytest.raises(DatasetError, match=r"main_data\.hdf5 is unreadable") as error:
        load_task_data("boxclose", "general", tmp_path)
    assert f"lcgym build boxclose --overwrite --root {tmp_path}" in str(error.value)
    with pytest.raises(SystemExit) as exit_info:
        main(["show", GENERAL_ID, "--root", str(tmp_path), "--verify"])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "unreadable" in err and "Traceback" not in err


def test_changed_content_fails_the_checksum(tmp_path, capsys):
    build(tiny(), root=tmp_path, progress=False)
    hdf5, _ = _files(tmp_path)
    assert main(["show", GENERAL_ID, "--root", str(tmp_path), "--verify"]) == 0
    assert "matches the build's" in capsys.readouterr().out
    with h5py.File(hdf5, "r+") as file:
        actions = file["episode_0/actions"]
        actions[0, 0] = actions[0, 0] + 0.5
    with pytest.raises(DatasetError, match=r"differs from the \w+ recorded at build time"):
        load_task_data("boxclose", "general", tmp_path)
