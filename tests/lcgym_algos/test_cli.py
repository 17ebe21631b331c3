import json

import pytest
import torch

from lcgym.cli import main as lcgym_main
from lcgym_algos import available_learners
from lcgym_algos import demo as demo_module
from lcgym_algos.bench.cli import main as bench_main
from lcgym_algos.cli import eval_main, parse_overrides, train_main
from lcgym_algos.demo import main as demo_main


def _bad(run, argv, capsys):
    """Run a CLI expecting bad input: (exit code, stderr)."""
    with pytest.raises(SystemExit) as exit_info:
        run(argv)
    return exit_info.value.code, capsys.readouterr().err


def test_parse_overrides():
    assert parse_overrides(["steps=10", "critic.backbone=tiny", "hidden=(8, 8)", "lr=1e-3"]) == {
        "steps": 10,
        "critic.backbone": "tiny",
        "hidden": (8, 8),
        "lr": 1e-3,
    }
    with pytest.raises(ValueError, match="not key=value"):
        parse_overrides(["steps"])


def test_train_eval_play(tiny_root, tmp_path, capsys):
    out = tmp_path / "run"
    config = tmp_path / "bc.toml"
    config.write_text("hidden = [16]\nlog_every = 5\n")
    argv = ["--task", "boxclose", "--algo", "bc", "--root", str(tiny_root), "--out", str(out)]
    extra = ["--episodes", "2", "--config", str(config), "steps=10", "device='cpu'"]
    assert lcgym_main(["train", *argv, *extra]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert summary["step"] == 10 and "success" in summary
    assert (out / "log.csv").exists() and (out / "model" / "config.json").exists()
    model = str(out / "model")
    records = tmp_path / "records.json"
    assert lcgym_main(["eval", "--model", model, "--episodes", "3", "--records", str(records)]) == 0
    result = json.loads(capsys.readouterr().out.strip())
    assert result["episodes"] == 3 and result["algorithm"] == "bc"
    assert len(json.loads(records.read_text())) == 3
    two = tmp_path / "two.json"
    assert eval_main(["--model", model, "--episodes", "2", "--records", str(two)]) == 0  # alias
    again = json.loads(capsys.readouterr().out.strip())
    # the saved model on the training run's 2 evaluation seeds: the same episodes
    lengths = [r["length"] for r in json.loads(two.read_text())]
    assert again["success"] == summary["success"] and sum(lengths) / 2 == summary["length"]
    assert lcgym_main(["play", "--model", model, "--seed", "1"]) == 0
    played = capsys.readouterr().out
    assert "actions by bc" in played and "success: " in played
    assert lcgym_main(["play", "--model", model, "--seed", "1"]) == 0
    assert capsys.readouterr().out == played
    code, err = _bad(lcgym_main, ["play", "--model", model, "--task", "sweep"], capsys)
    assert code == 2 and "boxclose model" in err


def test_train_alias_writes_a_run(tiny_root, tmp_path, capsys):
    out = tmp_path / "alias"
    argv = ["--task", "boxclose", "--algo", "bc", "--seed", "2", "--root", str(tiny_root)]
    # overrides before and after flags
    assert train_main([*argv, "steps=3", "--out", str(out), "--episodes", "0", "hidden=(8,)"]) == 0
    config = json.loads((out / "model" / "config.json").read_text())["config"]
    assert config["seed"] == 2 and config["steps"] == 3 and config["hidden"] == [8]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--task", "boxclose", "--algo", "nope"], "unknown algorithm 'nope'"),
        (["--algo", "bc"], "--task is required"),
        (["--task", "hammerr", "--algo", "bc"], "unknown task 'hammerr'"),
        (["--task", "boxclose", "--algo", "bc", "steps"], "not key=value"),
        (["--task", "boxclose", "--algo", "bc", "--protocol", "gpu9"], "unknown protocol"),
        (["--task", "boxclose", "--algo", "bc", "steps=abc"], "steps='abc': expected an integer"),
        (["--task", "boxclose", "--algo", "bc", "lr=-1"], "lr=-1: must be positive"),
        (["--task", "boxclose", "--algo", "bc", "lr=nan"], "lr='nan': expected a number"),
        (["--task", "boxclose", "--algo", "bc", "batch_size=0"], "batch_size=0: must be positive"),
        (["--task", "boxclose", "--algo", "bc", "hidden=(0,)"], "sizes must be positive"),
        (["--task", "boxclose", "--algo", "bc", "critic.epochs=5"], "no field 'critic' (a field"),
        (["--task", "boxclose", "--algo", "cql", "lc_weight=5.0"], "cql has no field 'lc_weight'"),
        (["--task", "boxclose", "--algo", "bc", "--out", "/proc/no/run"], "--out: cannot create"),
        (["--task", "boxclose", "--algo", "bc", "--threads", "0"], "--threads must be ≥ 1"),
        (["--task", "boxclose", "--algo", "bc", "--episodes", "-5"], "--episodes must be ≥ 0"),
        (["--task", "boxclose", "--algo", "bc", "device='cuda'"], "device='cuda': this machine"),
        (["--task", "boxclose", "--algo", "bc", "--stpes", "3"], "unrecognized arguments: --stpes"),
        (["--task", "boxclose", "--algo", "lc-bc", "critic.kind=nosuch"], "kinds: captioner, "),
        (["--task", "boxclose", "--algo", "lc-bc", "critic.backbone=nosuch"], "critic.backbone="),
    ],
)
def test_bad_train_input(argv, message, tiny_root, capsys, monkeypatch):
    monkeypatch.setattr("torch.cuda.is_available", lambda: False)  # a CPU-only machine
    for run, prefix in ((train_main, []), (lcgym_main, ["train"])):
        code, err = _bad(run, [*prefix, *argv, "--root", str(tiny_root)], capsys)
        assert code == 2 and message in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1


def test_a_second_training_into_one_out_is_refused(tiny_root, tmp_path, capsys):
    from lcgym_algos.cli import run_lock

    out = tmp_path / "run"
    argv = ["train", "--task", "boxclose", "--algo", "bc", "--root", str(tiny_root)]
    argv += ["--out", str(out), "--episodes", "0", "steps=10", "log_every=5", "hidden=(8,)"]
    out.mkdir()
    with run_lock(out):  # another training holds the folder
        code, err = _bad(lcgym_main, argv, capsys)
    assert code == 2 and f"a training into {out} is already running (pid " in err
    assert not (out / "log.csv").exists()
    lock = out / ".lcgym-locks" / "train.lock"
    lock.write_text("999999999")  # left by a killed training: no process holds it
    assert lcgym_main(argv) == 0
    assert len((out / "log.csv").read_text().splitlines()) == 1 + 2  # steps 5, 10


def test_print_config_names_each_layer(tmp_path, capsys):
    config = tmp_path / "c.toml"
    config.write_text("batch_size = 8\n")
    argv = ["train", "--print-config", "--task", "boxclose", "--algo", "lc-bc", "--protocol", "cpu"]
    assert lcgym_main([*argv, "--config", str(config), "--seed", "4", "steps=7"]) == 0
    out = capsys.readouterr().out
    lines = set(out.splitlines())
    assert {
        "batch_size = 8  # config file",
        "steps = 7  # command line",
        "seed = 4  # command line",
        "critic.backbone = 'tiny'  # protocol",
    } <= lines
    assert any(line.endswith("# default") for line in lines)
    assert any(line.endswith("# task file") for line in lines)
    code, err = _bad(lcgym_main, ["train", "--algo", "nope", "--print-config"], capsys)
    assert code == 2 and "unknown algorithm 'nope'" in err


def test_bad_eval_input(tiny_root, tmp_path, capsys):
    for run, prefix in ((eval_main, []), (lcgym_main, ["eval"])):
        code, err = _bad(run, [*prefix, "--model", str(tmp_path)], capsys)
        assert code == 2 and "no saved learner" in err
    out = tmp_path / "run"
    argv = ["train", "--task", "boxclose", "--algo", "bc", "--root", str(tiny_root)]
    assert lcgym_main([*argv, "--out", str(out), "--episodes", "0", "steps=2", "hidden=(8,)"]) == 0
    model = out / "model"
    blocked = tmp_path / "file"
    blocked.write_text("")
    code, err = _bad(
        lcgym_main, ["eval", "--model", str(model), "--records", f"{blocked}/r.json"], capsys
    )
    assert code == 2 and "--records: cannot create" in err
    code, err = _bad(lcgym_main, ["eval", "--model", str(model), "--threads", "0"], capsys)
    assert code == 2 and "--threads must be ≥ 1, got 0" in err
    weights = (model / "model.pt").read_bytes()
    state = torch.load(model / "model.pt", weights_only=False)
    at = weights.index(next(iter(state["modules"]["policy"].values())).numpy().tobytes()[:16])
    (model / "model.pt").write_bytes(weights[:at] + bytes([weights[at] ^ 1]) + weights[at + 1 :])
    code, err = _bad(lcgym_main, ["eval", "--model", str(model)], capsys)
    assert code == 2 and "does not match the sha256 recorded" in err
    (model / "model.pt").write_bytes(weights[: len(weights) // 2])  # truncated: checked first
    code, err = _bad(lcgym_main, ["eval", "--model", str(model)], capsys)
    assert code == 2 and "does not match the sha256 recorded" in err and "Traceback" not in err
    meta = json.loads((model / "config.json").read_text())
    del meta["model_sha256"]  # a save from before checksums: unpickled, then refused as unreadable
    (model / "config.json").write_text(json.dumps(meta))
    with pytest.warns(UserWarning, match="saved before checksums"):
        code, err = _bad(lcgym_main, ["eval", "--model", str(model)], capsys)
    assert code == 2 and "model.pt is unreadable" in err and "Traceback" not in err
    (model / "config.json").write_text("[1, 2]")
    code, err = _bad(lcgym_main, ["eval", "--model", str(model)], capsys)
    assert code == 2 and "(a JSON list, not an object" in err
    assert len(err.strip().splitlines()) == 1


def test_bench_run_defaults_come_from_the_registries(monkeypatch, tmp_path, capsys):
    from lcgym import list_tasks
    from lcgym_algos.bench import runner

    ran = []
    monkeypatch.setattr(runner, "ensure_datasets", lambda *args: None)
    monkeypatch.setattr(runner, "run_local", lambda jobs, workers: ran.extend(jobs))
    out = str(tmp_path / "bench")
    assert lcgym_main(["bench", "run", "--num-seeds", "1", "--out", out]) == 0
    assert {job.algo for job in ran} == set(available_learners())
    assert {job.task for job in ran} == {task.name for task in list_tasks()}
    ran.clear()
    assert (
        bench_main(["run", "--tasks", "sweep", "--algos", "bc", "--seeds", "3", "--out", out]) == 0
    )
    assert "--seeds is deprecated" in capsys.readouterr().err
    assert sorted(job.seed for job in ran) == [0, 1, 2]
    ran.clear()
    argv = ["run", "--tasks", "sweep", "--algos", "bc", "--seed-list", "4,2", "--out", out]
    assert bench_main(argv) == 0
    assert [job.seed for job in ran] == [4, 2]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["run", "--algos", "nope", "--tasks", "boxclose"], "unknown algorithm 'nope'"),
        (["run", "--tasks", "hammerr", "--algos", "bc"], "unknown task 'hammerr'"),
        (["run", "--num-seeds", "0"], "--num-seeds must be at least 1"),
        (["run", "--seed-list", "1,1"], "seeds must be distinct and >= 0"),
        (["run", "--seed-list", "one"], "not a comma list of seeds"),
        (["run", "--protocol", "gpu9"], "unknown protocol 'gpu9'"),
        (["run", "--workers", "0"], "--workers must be ≥ 1, got 0"),
        (["run", "--dry-run", "--algos", "bc", "steps=abc"], "steps='abc': expected an integer"),
        (["table"], "no records"),
        (["plot"], "no records"),
    ],
)
def test_bad_bench_input(argv, message, tmp_path, capsys):
    out = ["--out", str(tmp_path / "bench")]
    if argv[0] == "plot":
        out += ["--dest", str(tmp_path / "plots")]
    for run, prefix in ((bench_main, []), (lcgym_main, ["bench"])):
        code, err = _bad(run, [*prefix, *argv, *out], capsys)
        assert code == 2 and message in err and "Traceback" not in err
    assert not (tmp_path / "plots").exists()  # a failed plot leaves no empty folder


def test_demo_main_job_on_tiny_settings(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(demo_module, "DEMO", {"bc": {"steps": 5, "hidden": (8,)}})
    argv = ["--tasks", "boxclose", "--scale", "0.002", "--episodes", "1", "--root", str(tmp_path)]
    assert lcgym_main(["demo", *argv]) == 0
    out = capsys.readouterr().out
    assert "boxclose: D_E" in out and "bc " in out
    assert demo_main(argv) == 0  # the alias, reusing the demo's datasets
    assert "boxclose: D_E" in capsys.readouterr().out


def test_bad_demo_input(tiny_root, capsys):
    for run, prefix in ((demo_main, []), (lcgym_main, ["demo"])):
        code, err = _bad(run, [*prefix, "--episodes", "0"], capsys)
        assert code == 2 and "--episodes at least 1" in err
        code, err = _bad(run, [*prefix, "--root", str(tiny_root)], capsys)
        assert code == 2 and "another recipe" in err


class _KilledAt:
    """A BatchSampler whose ``n``-th draw (counted over all instances) raises KeyboardInterrupt."""

    def __init__(self, base, n):
        self.base, self.n, self.calls = base, n, 0

    def __call__(self, *args, **kwargs):
        sampler, killer = self.base(*args, **kwargs), self

        class Killed:
            def next(self):
                killer.calls += 1
                if killer.calls == killer.n:
                    raise KeyboardInterrupt
                return sampler.next()

            def state_dict(self):
                return sampler.state_dict()

            def load_state_dict(self, state):
                sampler.load_state_dict(state)

        return Killed()


def _weights(model_dir):
    import torch

    state = torch.load(model_dir / "model.pt", weights_only=False)

    def flat(tree, prefix=""):
        if isinstance(tree, dict):
            for key, value in tree.items():
                yield from flat(value, f"{prefix}{key}.")
        elif isinstance(tree, torch.Tensor):
            yield prefix, tree

    return dict(flat(state))


def _rows(path):
    import csv

    with open(path, newline="") as file:
        return [{k: v for k, v in row.items() if k != "time"} for row in csv.DictReader(file)]


@pytest.mark.parametrize("where", ["critic", "policy"])
def test_a_killed_train_resumes_bit_identically_in_every_stage(
    where, tiny_root, tmp_path, monkeypatch, capsys
):
    import torch

    from lcgym_algos import loop
    from lcgym_algos.critics import base as critic_base

    settings = [
        "--task", "boxclose", "--algo", "lc-bc-reward", "--root", str(tiny_root),
        "--episodes", "0", "steps=12", "hidden=(16,)", "log_every=2", "checkpoint_every=3",
        "critic.hidden=(16,)", "critic.steps=9", "critic.holdout=0.3", "critic.eval_every=2",
        "critic.patience=0", "device='cpu'",
    ]  # fmt: skip
    whole = tmp_path / "whole"
    assert lcgym_main(["train", *settings, "--out", str(whole)]) == 0
    err = capsys.readouterr().err
    assert "critic reward: critic 9 updates" in err and "policy: 12 updates" in err
    killed = tmp_path / "killed"
    module = critic_base if where == "critic" else loop
    monkeypatch.setattr(module, "BatchSampler", _KilledAt(module.BatchSampler, 8))
    with pytest.raises(KeyboardInterrupt):
        lcgym_main(["train", *settings, "--out", str(killed)])
    assert (killed / "checkpoint.pt").exists()  # one checkpoint for every stage
    monkeypatch.undo()
    capsys.readouterr()
    assert lcgym_main(["train", *settings, "--out", str(killed)]) == 0
    err = capsys.readouterr().err
    assert ("resumed at update 6" if where == "critic" else "resumed from") in err
    a, b = _weights(whole / "model"), _weights(killed / "model")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    for log in ("log.csv", "critic/log.csv"):
        assert _rows(whole / log) == _rows(killed / log)  # no step twice, none missing
    times = [float(r["time"]) for r in __import__("csv").DictReader(open(killed / "log.csv"))]
    assert times == sorted(times)  # one clock across the resume


def test_a_changed_config_on_resume_names_the_field(tiny_root, tmp_path, capsys):
    settings = ["--task", "boxclose", "--algo", "bc", "--root", str(tiny_root), "--episodes", "0"]
    out = ["--out", str(tmp_path / "run"), "hidden=(8,)", "device='cpu'"]
    assert lcgym_main(["train", *settings, *out, "steps=4"]) == 0
    code, err = _bad(lcgym_main, ["train", *settings, *out, "steps=4", "lr=0.5"], capsys)
    assert code == 2 and "lr: 0.01 -> 0.5" in err and "Traceback" not in err


@pytest.mark.parametrize(
    ("draw", "message"),
    # stage 1: 3 updates x 2 draws (grad_accum); finetune: 1 draw per update, checkpoint at 2, 4
    [(7, "captioner finetune: 5 updates"), (11, "finetune: resumed at update 4")],
)
def test_a_captioner_killed_in_its_second_stage_resumes_bit_identically(
    draw, message, tiny_root, tmp_path, monkeypatch, capsys
):
    import torch

    from lcgym_algos.critics import base as critic_base

    settings = [
        "--task", "boxclose", "--algo", "lc-bc", "--root", str(tiny_root), "--episodes", "0",
        "steps=4", "hidden=(16,)", "checkpoint_every=2", "critic.backbone='tiny'",
        "critic.tiny_hidden=16", "critic.tiny_layers=1", "critic.tiny_heads=2",
        "critic.projector_steps=3", "critic.steps=5", "critic.batch_size=16",
        "critic.projector_batch_size=16", "critic.holdout=0.3", "critic.eval_every=2",
        "critic.patience=0", "device='cpu'",
    ]  # fmt: skip
    whole = tmp_path / "whole"
    assert lcgym_main(["train", *settings, "--out", str(whole)]) == 0
    assert "projector 3 updates, finetune 5 updates" in capsys.readouterr().err
    killed = tmp_path / "killed"
    monkeypatch.setattr(critic_base, "BatchSampler", _KilledAt(critic_base.BatchSampler, draw))
    with pytest.raises(KeyboardInterrupt):
        lcgym_main(["train", *settings, "--out", str(killed)])
    monkeypatch.undo()
    capsys.readouterr()
    assert lcgym_main(["train", *settings, "--out", str(killed)]) == 0
    err = capsys.readouterr().err
    assert message in err and "projector: " not in err  # the finished stage is not redone
    a, b = _weights(whole / "model"), _weights(killed / "model")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    rows = _rows(killed / "critic/log.csv")
    assert rows == _rows(whole / "critic/log.csv")
    steps = [r["step"] for r in rows]
    assert len(steps) == len(set(steps))  # one row per step: a step's losses side by side
    assert rows[-1]["finetune_loss"] and rows[-1]["held_out_loss"]


def _help(argv, monkeypatch, capsys) -> str:
    """``lcgym argv --help`` on one wide line per option (no wrapping inside a name)."""
    monkeypatch.setenv("COLUMNS", "1000")
    with pytest.raises(SystemExit) as exit_info:
        lcgym_main([*argv, "--help"])
    assert exit_info.value.code == 0
    return capsys.readouterr().out


def test_help_texts_list_every_registered_task_protocol_and_table_kind(monkeypatch, capsys):
    """The lists in the help come from the registries, so a new task, protocol, bench
    subcommand or table kind shows up without editing a help string."""
    from pathlib import Path

    from lcgym.core.task import list_tasks
    from lcgym_algos.bench.cli import BENCH_COMMANDS
    from lcgym_algos.bench.report import KINDS
    from lcgym_algos.bench.runner import packaged_protocols

    tasks = [t.name for t in list_tasks()]
    protocols = packaged_protocols()
    assert {"cpu", "cpu-v2", "paper"} <= set(protocols) and len(tasks) == 8
    top = _help([], monkeypatch, capsys)
    assert all(task in top for task in tasks)
    assert "run | table | plot | scarcity" in top
    bench = _help(["bench"], monkeypatch, capsys)
    assert all(f"    {name} " in bench for name in BENCH_COMMANDS)
    assert set(BENCH_COMMANDS) == {"run", "table", "plot", "scarcity"}
    for argv in (["train"], ["bench", "run"], ["bench", "table"], ["bench", "scarcity"]):
        text = _help(argv, monkeypatch, capsys)
        assert all(protocol in text for protocol in protocols), argv
    for argv in (["build"], ["train"], ["bench", "run"], ["play"]):
        text = _help(argv, monkeypatch, capsys)
        assert all(task in text for task in tasks), argv
    table = _help(["bench", "table"], monkeypatch, capsys)
    assert all(kind in table for kind in KINDS) and "(default: all)" in table
    assert all(algo in _help(["train"], monkeypatch, capsys) for algo in available_learners())
    # defaults are shown
    assert "(default: 1.0)" in _help(["build"], monkeypatch, capsys)
    assert "(default: cpu-v2)" in _help(["bench", "run"], monkeypatch, capsys)
    assert "(default: 0.05)" in _help(["demo"], monkeypatch, capsys)
    # and the CLI page names them all too
    page = (Path(__file__).resolve().parents[2] / "docs" / "cli.md").read_text()
    assert all(f"`{task}`" in page for task in tasks)
    assert all(f"`bench {name}`" in page for name in BENCH_COMMANDS)
    assert all(f"`{protocol}`" in page for protocol in protocols)


def test_demo_reports_its_evaluation_noise():
    """Wilson intervals (reference values: Newcombe 1998, table I) and the difference's
    hybrid score interval: 10 points at 20 episodes each is undecided."""
    for k, n, expected in ((81, 263, (0.2553, 0.3662)), (15, 148, (0.0624, 0.1605))):
        low, high = demo_module.wilson_interval(k, n)
        assert (round(low, 4), round(high, 4)) == expected
    assert (
        demo_module.wilson_interval(0, 20)[0] == 0.0
        and demo_module.wilson_interval(20, 20)[1] == 1.0
    )
    d, low, high = demo_module.difference_interval((17, 20), (15, 20))
    assert round(d, 6) == 0.1 and low < 0 < high
    (line,) = demo_module.comparison_lines([("bc", 15, 20), ("lc-bc", 17, 20)])
    assert line.startswith("lc-bc - bc: +10.0 points, 95% interval [-15.2, +34.0]")
    assert "undecided" in line
    (line,) = demo_module.comparison_lines([("bc", 2, 20), ("lc-bc", 18, 20)])
    assert "excludes 0" in line
