import json

import pytest

from lcgym_algos.cli import eval_main, parse_overrides, train_main


def test_parse_overrides():
    assert parse_overrides(["steps=10", "critic.backbone=tiny", "hidden=(8, 8)", "lr=1e-3"]) == {
        "steps": 10,
        "critic.backbone": "tiny",
        "hidden": (8, 8),
        "lr": 1e-3,
    }
    with pytest.raises(ValueError, match="not key=value"):
        parse_overrides(["steps"])


def test_train_then_eval(tiny_root, tmp_path, capsys):
    out = tmp_path / "run"
    config = tmp_path / "bc.toml"
    config.write_text("hidden = [16]\nlog_every = 5\n")
    code = train_main(
        [
            "--task",
            "boxclose",
            "--algo",
            "bc",
            "--root",
            str(tiny_root),
            "--out",
            str(out),
            "--episodes",
            "2",
            "--config",
            str(config),
            "steps=10",
            "device='cpu'",
        ]
    )
    assert code == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 10 and 0.0 <= summary["success"] <= 1.0
    assert (out / "log.csv").exists() and (out / "model" / "config.json").exists()
    records = tmp_path / "records.json"
    assert (
        eval_main(["--model", str(out / "model"), "--episodes", "3", "--records", str(records)])
        == 0
    )
    result = json.loads(capsys.readouterr().out.strip())
    assert result["episodes"] == 3 and result["algorithm"] == "bc"
    assert len(json.loads(records.read_text())) == 3


def test_unknown_algorithm_is_a_clear_cli_error(tiny_root, capsys):
    with pytest.raises(SystemExit) as exit_info:
        train_main(["--task", "boxclose", "--algo", "nope", "--root", str(tiny_root)])
    assert exit_info.value.code == 2
    assert "unknown algorithm 'nope'" in capsys.readouterr().err
