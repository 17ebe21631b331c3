"""The benchmark harness: protocols, resumable runs with records, tables, plots, Ray."""

import importlib.util
import json

import pytest

from lcgym_algos.bench import load_protocol, load_records, make_jobs, plot, render, run_local
from lcgym_algos.bench.cli import main as bench_main
from lcgym_algos.bench.runner import run_ray

PROTOCOL = """
name = "test"
description = "tiny"
episodes = 2
eval_every = 4
reductions = ["everything"]
[algos.bc]
steps = 8
hidden = [16]
[algos.lc-bc-reward]
steps = 8
hidden = [16]
critic = { hidden = [16], steps = 5 }
"""


@pytest.fixture
def protocol_file(tmp_path):
    path = tmp_path / "test.toml"
    path.write_text(PROTOCOL)
    return path


def test_packaged_protocols():
    cpu, paper = load_protocol("cpu"), load_protocol("paper")
    assert cpu.reductions and not paper.reductions
    assert cpu.overrides("lc-bc")["critic.backbone"] == "tiny"
    assert paper.overrides("lc-bc")["critic.backbone"] == "smollm2-135m"
    with pytest.raises(ValueError, match="unknown protocol 'gpu9'"):
        load_protocol("gpu9")


def test_runs_write_records_and_resume(tiny_root, tmp_path, protocol_file):
    out = str(tmp_path / "bench")
    jobs = make_jobs(
        ["boxclose"],
        ["bc", "lc-bc-reward"],
        range(2),
        str(protocol_file),
        out,
        str(tiny_root),
        {"device": "cpu"},
    )
    # the protocol name inside the file names the records folder
    assert len(jobs) == 4
    run_local(jobs, workers=1)
    records = load_records(out, str(protocol_file))
    assert len(records) == 4
    critic_records = [r for r in records if r["algo"] == "lc-bc-reward"]
    # one critic shared by both policy seeds, its report copied into each record
    assert [r["critic"]["reused"] for r in sorted(critic_records, key=lambda r: r["seed"])] == [
        False,
        True,
    ]
    assert len({r["critic"]["file"] for r in critic_records}) == 1
    assert all("gate" in r["critic"]["report"] for r in critic_records)
    record = records[0]
    assert {
        "config",
        "versions",
        "git_commit",
        "datasets",
        "episodes",
        "history",
        "wall_time_s",
    } <= set(record)
    assert len(record["episodes"]) == 2 and len(record["datasets"]["general"]["sha256"]) == 64
    assert any("success" in row for row in record["history"])
    assert (
        make_jobs(
            ["boxclose"],
            ["bc", "lc-bc-reward"],
            range(2),
            str(protocol_file),
            out,
            str(tiny_root),
            {"device": "cpu"},
        )
        == []
    )
    for fmt, marker in (("md", "**"), ("csv", "boxclose_mean"), ("tex", "\\textbf")):
        from lcgym_algos.bench import summarise

        assert marker in render(summarise(records), fmt)
    paths = plot(records, tmp_path / "plots")
    assert all(p.exists() and p.stat().st_size > 0 for p in paths) and len(paths) == 2


def test_cli_table_and_errors(tiny_root, tmp_path, protocol_file, capsys):
    out = tmp_path / "bench"
    assert (
        bench_main(
            [
                "run",
                "--tasks",
                "boxclose",
                "--algos",
                "bc,lc-bc-reward",
                "--seeds",
                "1",
                "--critics",
                str(tmp_path / "shared"),
                "--protocol",
                str(protocol_file),
                "--root",
                str(tiny_root),
                "--out",
                str(out),
                "--workers",
                "1",
                "device='cpu'",
            ]
        )
        == 0
    )
    capsys.readouterr()
    # --critics is honoured; one critic (not one per seed), its report beside it
    assert len(list((tmp_path / "shared").rglob("reward-*.pt"))) == 1
    (report_file,) = (tmp_path / "shared").rglob("reward-*.report.json")
    report = json.loads(report_file.read_text())
    assert report["kind"] == "reward" and "passed" in report["gate"]
    assert bench_main(["table", "--protocol", str(protocol_file), "--out", str(out)]) == 0
    assert "| bc |" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        bench_main(
            [
                "run",
                "--algos",
                "nope",
                "--root",
                str(tiny_root),
                "--out",
                str(out),
                "--tasks",
                "boxclose",
                "--protocol",
                str(protocol_file),
            ]
        )
    assert "unknown algorithm 'nope'" in capsys.readouterr().err


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray not installed")
def test_two_tiny_jobs_on_a_local_ray_instance(tiny_root, tmp_path, protocol_file):
    out = str(tmp_path / "ray")
    jobs = make_jobs(
        ["boxclose"], ["bc"], range(2), str(protocol_file), out, str(tiny_root), {"device": "cpu"}
    )
    records = run_ray(jobs)
    assert sorted(r["seed"] for r in records) == [0, 1]
    assert len(list((tmp_path / "ray").rglob("seed*.json"))) == 2
    assert json.loads(next((tmp_path / "ray").rglob("seed0.json")).read_text())["algo"] == "bc"


def test_the_bench_accepts_maze_and_parking(tmp_path, protocol_file):
    pytest.importorskip("highway_env")
    from lcgym.data import Behaviour, MixtureEntry, Recipe, build
    from lcgym_algos.config import make_config

    assert make_config("bc", task="parking").lr == 1e-4
    assert make_config("lc-bc-classifier", task="parking").lr == 1e-2
    assert make_config("bc", task="maze").activation == "tanh"
    root = tmp_path / "minari"
    recipe = Recipe(
        task="parking",
        seed=1,
        expert_episodes=2,
        mixture=(MixtureEntry(Behaviour("random", "random"), steps=40),),
    )
    build(recipe, root=root, progress=False)
    out = str(tmp_path / "bench")
    jobs = make_jobs(["parking"], ["bc"], range(1), str(protocol_file), out, str(root))
    assert len(make_jobs(["maze"], ["bc", "dp"], range(2), str(protocol_file), out)) == 4
    (record,) = run_local(jobs, workers=1)
    assert record["task"] == "parking" and len(record["episodes"]) == 2


def test_the_critic_cache_key_follows_the_data_and_the_normalizer(tiny_data, tmp_path):
    import dataclasses

    from lcgym_algos.bench.runner import Job, critic_path
    from lcgym_algos.critics import RewardConfig
    from lcgym_algos.data import Normalizer

    _, general = tiny_data
    job = Job("boxclose", "lc-bc-reward", 0, "cpu", str(tmp_path))
    config = RewardConfig()
    normalizer = Normalizer.fit(general)
    path = critic_path(job, config, general, normalizer)
    assert path == critic_path(dataclasses.replace(job, seed=3), config, general, normalizer)
    relabelled = dataclasses.replace(general, label_reward=general.label_reward.clone())
    relabelled.label_reward[0] += 1.0
    assert critic_path(job, config, relabelled, normalizer) != path
    text = dataclasses.replace(general, labels=["x", *general.labels[1:]])
    assert critic_path(job, config, text, normalizer) != path
    shifted = Normalizer.fit(general)
    shifted.obs_mean += 1e-3
    assert critic_path(job, config, general, shifted) != path
    assert critic_path(job, dataclasses.replace(config, epochs=2), general, normalizer) != path


def test_cells_whose_critic_misses_the_gate_get_a_dagger():
    from lcgym_algos.bench import summarise

    def record(algo, passed):
        critic = None if passed is None else {"report": {"gate": {"passed": passed}}}
        return {"task": "boxclose", "algo": algo, "seed": 0, "success": 0.5, "critic": critic}

    records = [record("bc", None), record("lc-bc-reward", False), record("lc-bc-classifier", True)]
    table = render(summarise(records), "md")
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()}
    assert "†" in rows["lc-bc-reward"] and "†" not in rows["lc-bc-classifier"]
    assert "†" not in rows["bc"] and "misses the critic gate" in table
    assert "\\dagger" in render(summarise(records), "tex")
