"""The benchmark harness: protocols, resumable runs with records, tables, plots, Ray."""

import importlib.util
import json

import pytest
import torch

from lcgym.core.task import get_task
from lcgym_algos.bench import load_protocol, load_records, make_jobs, plot, render, run_local
from lcgym_algos.bench.cli import main as bench_main
from lcgym_algos.bench.runner import run_ray, same_run
from lcgym_algos.loop import policy_bounds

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


def test_protocol_v2_settles_every_learner_and_pairs_its_schedules():
    from lcgym_algos import make_config
    from lcgym_algos.config import config_record, critic_of, resolve_config
    from lcgym_algos.registry import available_learners, family_of

    def record(name, task, overrides):
        config, run, _ = resolve_config(name, task, [("protocol", overrides)])
        return config_record(config, run)

    v2 = load_protocol("cpu-v2")
    assert v2.version == 2 and v2.endpoint_evals == 3 and v2.final_episodes == 100
    for algo in available_learners():
        if algo not in v2.algos:
            continue
        own = v2.overrides(algo)
        assert own["lr_schedule"] == "cosine" and own["warmup_steps"] > 0
        baseline = family_of(algo).lower()
        if baseline not in available_learners():  # offline RL: no critic-free twin to pair
            continue
        keys = ["steps", "lr_schedule", "warmup_steps", "eval_every"]
        if critic_of(make_config(algo)) is not None:  # an LC variant: its baseline's run
            keys += ["lr", "batch_size"]
        for task in ("boxclose", "sweep"):
            mine = record(algo, task, own)
            theirs = record(baseline, task, v2.overrides(baseline))
            for key in keys:
                assert mine[key] == theirs[key], (task, algo, key)  # its baseline's schedule
            assert mine.get("ema") == theirs.get("ema")
        if "critic.kind" in own or "critic.epochs" in own:
            assert own["critic.holdout"] == 0.1 and own["critic.schedule"] == "cosine"


def test_protocol_settings_that_cannot_work_fail_on_load(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nendpoint_evals = 3\n')
    with pytest.raises(ValueError, match="need eval_every"):
        load_protocol(str(path))
    path.write_text('name = "bad"\nendpoint_evals = 0\neval_every = 2\n')
    with pytest.raises(ValueError, match="must be ≥ 1"):
        load_protocol(str(path))


def test_endpoint_protocol_reports_the_mean_of_the_last_evaluations(tiny_root, tmp_path):
    path = tmp_path / "endpoint.toml"
    path.write_text(
        PROTOCOL.replace('name = "test"', 'name = "endpoint"').replace(
            "eval_every = 4", "eval_every = 3\nfinal_episodes = 3\nendpoint_evals = 2"
        )
    )
    (job,) = make_jobs(["boxclose"], ["bc"], [0], str(path), str(tmp_path), str(tiny_root))
    (record,) = run_local([job], workers=1)
    evals = [(r["step"], r["success"], r["episodes"]) for r in record["history"] if "success" in r]
    # evaluations at 3, 6 and the last update (8); the last two with final_episodes each
    assert [(step, n) for step, _, n in evals] == [(3, 2.0), (6, 3.0), (8, 3.0)]
    endpoint = record["endpoint"]
    assert endpoint["steps"] == [6, 8] and endpoint["episodes_each"] == 3
    assert endpoint["success_each"] == [evals[1][1], evals[2][1]]
    assert record["success"] == pytest.approx((evals[1][1] + evals[2][1]) / 2)
    assert len(record["episodes"]) == 3  # the last evaluation's episodes, none repeated
    assert record["protocol_version"] == 1


def test_a_task_may_take_fewer_episodes_before_the_endpoint(tiny_root, tmp_path):
    """[tasks.<task>] episodes: that task's evaluations before the endpoint only; the endpoint
    (final_episodes, the same seeds) and other tasks keep the protocol's, over processes too."""
    path = tmp_path / "per-task.toml"
    path.write_text(
        PROTOCOL.replace('name = "test"', 'name = "per-task"').replace(
            "eval_every = 4", "eval_every = 3\nfinal_episodes = 3\nendpoint_evals = 2"
        )
        + "[tasks.boxclose]\nepisodes = 1\n"
    )
    protocol = load_protocol(str(path))
    assert (protocol.episodes_for("boxclose"), protocol.episodes_for("Sweep")) == (1, 2)
    (job,) = make_jobs(
        ["boxclose"], ["bc"], [0], str(path), str(tmp_path), str(tiny_root), eval_workers=2
    )
    (record,) = run_local([job], workers=1)
    evals = [(r["step"], r["episodes"]) for r in record["history"] if "success" in r]
    assert evals == [(3, 1.0), (6, 3.0), (8, 3.0)]
    assert [e["seed"] for e in record["episodes"]] == [10**9, 10**9 + 1, 10**9 + 2]
    assert load_protocol("cpu-v2").episodes_for("blockpush") < load_protocol("cpu-v2").episodes


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("[tasks.nosuchtask]\nepisodes = 1\n", "nosuchtask"),
        ("[tasks.BoxClose]\nepisodes = 1\n", "name the task as 'boxclose'"),
        ("[tasks.boxclose]\nepisode = 1\n", r"unknown setting\(s\) episode; known: episodes"),
        ("[tasks.boxclose]\nepisodes = 0\n", "episodes must be an integer ≥ 1, got 0"),
        ("[tasks.boxclose]\nepisodes = 2.5\n", "episodes must be an integer ≥ 1, got 2.5"),
        ("[tasks.boxclose]\nepisodes = true\n", "episodes must be an integer ≥ 1, got True"),
        ("[tasks]\nboxclose = 3\n", "must be a table of settings, got 3"),
    ],
)
def test_bad_per_task_settings_fail_on_load(tmp_path, table, message):
    path = tmp_path / "bad.toml"
    path.write_text(
        PROTOCOL.replace("eval_every = 4", "eval_every = 4\nfinal_episodes = 3") + table
    )
    with pytest.raises(ValueError, match=message):
        load_protocol(str(path))


def test_per_task_episodes_need_the_endpoints_own_episode_count(tmp_path):
    """Without final_episodes the endpoint would take the task's episodes: refused."""
    path = tmp_path / "bad.toml"
    path.write_text(PROTOCOL + "[tasks.boxclose]\nepisodes = 1\n")
    with pytest.raises(ValueError, match="needs its own final_episodes > 0"):
        load_protocol(str(path))


def test_staged_learners_are_reported_on_their_last_stage(tiny_data):
    """TD3+BC and EDP pretrain on D_G, then fine-tune on D_E: every endpoint evaluation of a
    packaged protocol lies in the fine-tuning stage, and one that does not is refused."""
    from lcgym_algos import make_learner
    from lcgym_algos.bench.runner import EndpointEvaluator, Job, job_overrides, packaged_protocols

    expert, general = tiny_data
    staged = [(p, a) for p in packaged_protocols() for a in ("td3+bc", "edp")]
    checked = 0
    for protocol, algo in staged:
        spec = load_protocol(protocol)
        if not spec.uses_endpoint:  # one final evaluation, after the last stage
            continue
        checked += 1
        overrides, every = job_overrides(Job("boxclose", algo, 0, protocol, "-"), spec)
        learner = make_learner(algo, task="boxclose", seed=0, **overrides)
        total, start = policy_bounds(learner, len(expert), len(general))
        assert 0 < start < total, (protocol, algo)
        evaluator = EndpointEvaluator(spec, total, every, last_stage_start=start)
        assert evaluator.endpoint_steps[0] > start, (protocol, algo)
    assert checked >= 2
    with pytest.raises(ValueError, match="begin before the last training stage"):
        EndpointEvaluator(load_protocol("cpu-v2"), 6000, 500, last_stage_start=5000)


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
    page = tmp_path / "table.md"
    argv = ["table", "--protocol", str(protocol_file), "--out", str(out), "--write", str(page)]
    assert bench_main(argv) == 0
    printed = capsys.readouterr().out
    assert "| bc |" in printed
    # the written page is the printed table under a title, the command that wrote it and the
    # link to how to read it (a current protocol: no superseded banner)
    title, blank, command, blank2, reading, blank3, *rest = page.read_text().split("\n")
    assert title == f"# Results, protocol `{protocol_file}`" and not blank and not blank2
    assert command.startswith("Generated by `lcgym bench table --protocol ") and not blank3
    assert reading.startswith("How to read this table") and "reading_tables.md" in reading
    assert "\n".join(rest) == printed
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
    records = run_ray(jobs)  # two worker processes, one CPU each
    assert sorted(r["seed"] for r in records) == [0, 1]
    assert len(list((tmp_path / "ray").rglob("seed*.json"))) == 2
    assert json.loads(next((tmp_path / "ray").rglob("seed0.json")).read_text())["algo"] == "bc"
    serial = make_jobs(
        ["boxclose"], ["bc"], [1], str(protocol_file), str(tmp_path / "serial"), str(tiny_root),
        {"device": "cpu"},
    )  # fmt: skip
    (alone,) = run_local(serial, workers=1)
    (remote,) = [r for r in records if r["seed"] == 1]
    assert same_run(alone, remote) == dict.fromkeys(
        ("episodes", "success", "history", "config"), True
    )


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


def test_a_shared_critic_trains_under_its_cache_entrys_lock(tiny_data, tmp_path, monkeypatch):
    import fcntl

    import lcgym_algos.critics as critics
    from lcgym_algos.bench.runner import Job, critic_lock, shared_critic
    from lcgym_algos.critics import RewardConfig

    expert, general = tiny_data
    job = Job("boxclose", "lc-bc-reward", 0, "cpu", str(tmp_path))
    held = []
    make = critics.make_critic

    def spying_make_critic(*args, **kwargs):
        (lock,) = (tmp_path / "critics").rglob("*.lock")
        with open(lock) as handle:  # another process's attempt: refused while training runs
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
                held.append(False)
            except BlockingIOError:
                held.append(True)
        return make(*args, **kwargs)

    monkeypatch.setattr(critics, "make_critic", spying_make_critic)
    config = RewardConfig(kind="reward", steps=2, batch_size=8)
    _, path, reused, _ = shared_critic(job, config, expert, general)
    assert held and all(held) and not reused and critic_lock(path).exists()
    _, _, reused, _ = shared_critic(job, config, expert, general)  # the lock was released
    assert reused and all(held)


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


def test_critic_cells_show_a_dash_for_a_score_a_critic_does_not_have():
    from lcgym_algos.bench.report import critic_cells

    held_out = {"a_balanced_accuracy": float("nan"), "cosine": 0.25}  # an <M>-only captioner
    records = [{"critic": {"report": {"held_out": held_out}}}]
    assert critic_cells(records, ("a_balanced_accuracy", "cosine", "t_accuracy")) == (
        "– | 0.250 | –"
    )
    assert critic_cells([{"critic": None}], ("cosine",)) == "–"


def test_table_kinds_follow_the_registry_tables():
    from lcgym_algos.bench import summarise
    from lcgym_algos.bench.report import select_kind

    records = [
        {"task": "boxclose", "algo": a, "seed": 0, "success": v, "critic": None}
        for a, v in [("bc", 0.5), ("lc-bc", 0.6), ("cql", 0.1), ("edp", 0.7), ("x-unknown", 0.2)]
    ]
    assert {r["algo"] for r in select_kind(records, "offline-rl")} == {"lc-bc", "cql", "edp"}
    assert {r["algo"] for r in select_kind(records, "il")} == {"bc", "lc-bc"}
    assert select_kind(records, "all") == records
    with pytest.raises(ValueError, match="unknown table kind"):
        select_kind(records, "rl")
    table = render(summarise(select_kind(records, "offline-rl")), "md", by_family=False)
    rows = {line.split(" | ")[0].strip("| "): line for line in table.splitlines()}
    assert "**70.0" in rows["edp"] and "<u>60.0" in rows["lc-bc"]  # ranked across families
    assert "71.6 ± 5.2" in rows["edp"] and "10.0 ± 10.3" in rows["cql"]  # the paper's Table 3


def test_table_1_pairs_come_from_the_registry_metadata(monkeypatch):
    import lcgym_algos.registry as registry
    from lcgym_algos.bc import BCConfig, BCLearner
    from lcgym_algos.bench.report import comparisons

    algos = {"bc", "dp", "lc-bc", "lc-bc-reward", "lc-dp", "edp", "cql"}
    assert sorted(comparisons(algos)) == [
        ("edp", "dp"),
        ("lc-bc", "bc"),
        ("lc-bc", "lc-bc-reward"),
        ("lc-bc-reward", "bc"),
        ("lc-dp", "dp"),
    ]
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    registry.register_learner("my-bc", BCLearner, BCConfig, baseline="lc-bc", rivals=("dp",))
    assert sorted(comparisons({"my-bc", "lc-bc", "dp", "gone"})) == [
        ("my-bc", "dp"),
        ("my-bc", "lc-bc"),
    ]  # whatever its name; a learner no longer registered is paired with nothing


def test_table_3_pairs_each_offline_rl_learner_with_the_lc_learner_of_its_kind():
    from lcgym_algos.bench.report import offline_rl_comparisons, paired

    algos = {"lc-bc", "lc-dp", "lc-bc-reward", "cql", "td3+bc", "edp"}
    assert offline_rl_comparisons(algos) == [
        ("cql", "lc-bc"),
        ("edp", "lc-dp"),
        ("td3+bc", "lc-bc"),
    ]
    assert offline_rl_comparisons({"cql", "edp"}) == []  # no LC learner recorded yet
    records = [
        {"task": "sweep", "algo": a, "seed": seed, "success": v + 0.01 * seed, "critic": None}
        for a, v in [("lc-bc", 0.9), ("cql", 0.1)]
        for seed in range(3)
    ]
    (row,) = paired(records, offline_rl_comparisons({"lc-bc", "cql"}))
    assert (row.algo, row.baseline) == ("cql", "lc-bc")
    assert row.differences == pytest.approx((-80.0, -80.0, -80.0))


def test_paired_differences_use_common_seeds_and_say_undecided_when_the_interval_holds_zero():
    from lcgym_algos.bench.report import paired, render_paired

    def record(algo, seed, success, accuracy=None):
        critic = {"report": {"gate": {"a_balanced_accuracy": accuracy, "cosine": 0.6}}}
        return {"task": "boxclose", "algo": algo, "seed": seed, "success": success,
                "critic": critic if accuracy else None}  # fmt: skip

    records = [record("bc", s, v) for s, v in enumerate([0.5, 0.6, 0.7, 0.8])]
    records += [record("lc-bc", s, v, 0.91) for s, v in enumerate([0.6, 0.7, 0.8])]  # no seed 3
    records += [record("lc-bc-reward", s, v, 0.8) for s, v in enumerate([0.4, 0.7, 0.6, 0.9])]
    found = paired(records)
    rows = {(r.algo, r.baseline): r for r in found}
    # each against bc, and language against reward (the paper's third claim)
    assert list(rows) == [("lc-bc-reward", "bc"), ("lc-bc", "bc"), ("lc-bc", "lc-bc-reward")]
    assert rows["lc-bc", "bc"].differences == pytest.approx((10.0, 10.0, 10.0))
    assert rows["lc-bc", "bc"].verdict == "better"  # +10 on every seed: the interval is a point
    assert rows["lc-bc-reward", "bc"].mean == pytest.approx(0.0)
    assert rows["lc-bc-reward", "bc"].verdict == "undecided"
    low, high = rows["lc-bc-reward", "bc"].interval()
    assert low < 0 < high
    assert rows["lc-bc", "lc-bc-reward"].differences == pytest.approx((20.0, 0.0, 20.0))
    text = render_paired(found)
    assert "lc-bc − bc | 3 | +10.0" in text and "0.910" in text and "undecided" in text


def test_data_scarcity_runs_keep_whole_expert_episodes_apart_from_the_main_table(
    tiny_root, tmp_path, protocol_file
):
    from lcgym_algos import load_task_data
    from lcgym_algos.bench.report import (
        load_scarcity_records,
        pooled_scarce_pairs,
        scarcity_table,
    )

    out = str(tmp_path / "bench")
    with pytest.raises(ValueError, match="expert fractions"):
        make_jobs(["boxclose"], ["bc"], [0], str(protocol_file), out, expert_fractions=[0.0])
    jobs = make_jobs(
        ["boxclose"], ["bc", "lc-bc-reward"], range(2), str(protocol_file), out, str(tiny_root),
        expert_fractions=[0.5, 1.0],
    )  # fmt: skip
    assert len(jobs) == 8 and "expert0.5" in str(jobs[0].record_path)
    run_local(jobs, workers=1)
    assert len(load_records(out, str(protocol_file))) == 4  # the main table: fraction 1 only
    records = load_scarcity_records(out, str(protocol_file))
    episodes = load_task_data("boxclose", "expert", str(tiny_root)).episode.unique().numel()
    half = [r for r in records if r["expert_fraction"] == 0.5]
    assert len(half) == 4 and {r["expert_episodes"] for r in half} == {round(episodes / 2)}
    text = scarcity_table(records)
    assert "| boxclose | 0.5 | lc-bc-reward | 2 |" in text and "| boxclose | 1 | bc | 2 |" in text
    (pooled,) = pooled_scarce_pairs(records)  # the 0.5 share's two seeds; fraction 1 left out
    by = {(r["algo"], r["seed"]): r["success"] for r in half}
    assert pooled.algo == "lc-bc-reward" and pooled.differences == tuple(
        100.0 * (by["lc-bc-reward", s] - by["bc", s]) for s in (0, 1)
    )
    assert "| boxclose | < 1, pooled | lc-bc-reward | 2 |" in text
    assert bench_main(["scarcity", "--protocol", str(protocol_file), "--out", out,
                       "--dest", str(tmp_path / "plots")]) == 0  # fmt: skip
    assert (tmp_path / "plots" / "scarcity.png").exists()


def test_expert_fraction_is_seeded_and_keeps_whole_episodes(tiny_data):
    from lcgym_algos.data import episode_fraction

    expert, _ = tiny_data
    a, b = episode_fraction(expert, 0.5, 3), episode_fraction(expert, 0.5, 3)
    assert torch.equal(a.episode, b.episode) and len(a) < len(expert)
    for e in a.episode.unique():  # every kept episode whole
        assert (a.episode == e).sum() == (expert.episode == e).sum()
    assert episode_fraction(expert, 1.0, 3) is expert
    with pytest.raises(ValueError, match=r"\(0, 1\]"):
        episode_fraction(expert, 1.5, 0)


def test_a_killed_bench_run_resumes_from_its_last_evaluation_bit_identically(
    tiny_root, tmp_path, monkeypatch
):
    from lcgym_algos.bench.runner import EndpointEvaluator

    path = tmp_path / "endpoint.toml"
    path.write_text(
        PROTOCOL.replace('name = "test"', 'name = "endpoint"').replace(
            "eval_every = 4", "eval_every = 3\nfinal_episodes = 3\nendpoint_evals = 2"
        )
    )

    def job(out):
        (job,) = make_jobs(["boxclose"], ["bc"], [0], str(path), str(out), str(tiny_root))
        return job

    (whole,) = run_local([job(tmp_path / "whole")], workers=1)
    calls = []
    evaluate = EndpointEvaluator.__call__

    def killed_at_second_evaluation(self, learner):
        calls.append(learner.step)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return evaluate(self, learner)

    monkeypatch.setattr(EndpointEvaluator, "__call__", killed_at_second_evaluation)
    killed = job(tmp_path / "killed")
    with pytest.raises(KeyboardInterrupt):
        run_local([killed], workers=1)
    assert not killed.record_path.exists()
    assert (killed.record_path.with_suffix(".ckpt") / "checkpoint.pt").exists()
    monkeypatch.setattr(EndpointEvaluator, "__call__", evaluate)
    (resumed,) = run_local([killed], workers=1)

    def strip(history):
        return [{k: v for k, v in row.items() if k != "time"} for row in history]

    assert resumed["resumed"] and not whole["resumed"]
    assert strip(resumed["history"]) == strip(whole["history"])
    assert resumed["episodes"] == whole["episodes"] and resumed["success"] == whole["success"]
    assert not killed.record_path.with_suffix(".ckpt").exists()


def test_a_protocol_refuses_datasets_built_from_another_recipe(tiny_root, tmp_path, capsys):
    # tiny_root holds a 6-episode BoxClose build; a protocol with dataset_scale wants the
    # packaged recipe at that scale
    path = tmp_path / "scaled.toml"
    path.write_text(PROTOCOL.replace('name = "test"', 'name = "scaled"\ndataset_scale = 1.0'))
    argv = ["run", "--tasks", "boxclose", "--algos", "bc", "--num-seeds", "1"]
    argv += ["--protocol", str(path), "--root", str(tiny_root), "--out", str(tmp_path / "b")]
    with pytest.raises(SystemExit) as exit_info:
        bench_main(argv)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "built from another recipe (6 expert episodes)" in err
    assert "lcgym build boxclose --overwrite" in err
    assert load_protocol(str(path)).dataset_scale == 1.0


def test_holm_adjusts_for_the_number_of_comparisons():
    from lcgym_algos.bench.report import Paired, holm

    assert holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert holm([0.5]) == [0.5]
    pair = Paired("boxclose", "lc-bc", "bc", (1.0, 2.0, 3.0))
    # t = 2 / (1 / √3) = 3.46 with 2 degrees of freedom: p = 0.074
    assert pair.p_value == pytest.approx(0.0742, abs=1e-3)
    assert Paired("boxclose", "lc-bc", "bc", (2.0, 2.0)).p_value == 0.0
    from lcgym_algos.bench.report import render_paired

    rows = [pair, Paired("sweep", "lc-bc", "bc", (1.0, 2.0, 3.0)), Paired("x", "a", "b", (5.0,))]
    table = render_paired(rows).splitlines()
    assert table[2].split("|")[8].strip() == f"{min(1.0, 2 * pair.p_value):.3f}"  # family of 2
    assert table[4].split("|")[8].strip() == "–"  # one seed: not tested, not counted


def test_any_d3rlpy_algorithm_runs_in_the_bench_under_the_prefix_entry(tiny_root, tmp_path):
    if importlib.util.find_spec("d3rlpy") is None:
        pytest.skip("d3rlpy not installed")
    v2 = load_protocol("cpu-v2")
    assert v2.overrides("d3rlpy:IQLConfig")["steps"] == 5000  # the "d3rlpy:*" entry
    path = tmp_path / "p.toml"
    path.write_text(PROTOCOL + '[algos."d3rlpy:*"]\nsteps = 6\nbatch_size = 16\n')
    out = tmp_path / "bench"
    argv = ["--protocol", str(path), "--out", str(out)]
    run = ["run", "--tasks", "boxclose", "--algos", "d3rlpy:IQLConfig", "--num-seeds", "1"]
    assert bench_main([*run, "--root", str(tiny_root), "--workers", "1", *argv]) == 0
    (record,) = (out / "records").rglob("seed0.json")
    assert json.loads(record.read_text())["config"]["steps"] == 6
    assert bench_main(["table", "--kind", "offline-rl", *argv]) == 0


def test_protocol_critic_features_apply_only_where_a_task_declares_them():
    from lcgym_algos.bench.runner import load_protocol

    protocol = load_protocol("cpu-v2")
    assert protocol.overrides("lc-bc")["critic.features"] is True
    assert protocol.overrides("lc-bc", "boxclose")["critic.features"] is True
    assert protocol.overrides("lc-bc", "parking")["critic.features"] is False
    assert "critic.features" not in protocol.overrides("bc", "parking")


def test_a_dry_run_lists_what_is_left_with_its_core_hours_and_runs_nothing(tmp_path, capsys):
    path = tmp_path / "budgeted.toml"
    path.write_text(PROTOCOL + "[budget]\nbc = { s_per_run = 360 }\n")
    out = tmp_path / "bench"
    argv = ["run", "--tasks", "boxclose", "--algos", "bc,lc-bc-reward", "--num-seeds", "3"]
    argv += ["--protocol", str(path), "--out", str(out), "--root", str(tmp_path / "none")]
    assert bench_main([*argv, "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "6 runs to do under protocol 'test'" in text
    assert "| boxclose | bc | 1 | 3 | 360 | 0.30 |" in text
    assert "| boxclose | lc-bc-reward | 1 | 3 | – | – |" in text
    assert "total: 0.30 core-hours" in text and "not counted: lc-bc-reward" in text
    assert not out.exists()  # no datasets checked, nothing written
    assert "boxclose: " not in text  # one task: no per-task lines
    assert bench_main([*argv, "--pseudo-expert", "2,5", "--dry-run"]) == 0
    assert "| boxclose | bc | N=5 partition | 3 | 360 | 0.30 |" in capsys.readouterr().out
    two_tasks = [a if a != "boxclose" else "boxclose,sweep" for a in argv]
    assert bench_main([*two_tasks, "--num-seeds", "2", "--dry-run"]) == 0
    text = capsys.readouterr().out
    assert "boxclose: 0.20 core-hours\nsweep: 0.20 core-hours\ntotal: 0.40 core-hours" in text
    with pytest.raises(SystemExit) as exit_info:
        bench_main([*argv, "--pseudo-expert", "two", "--dry-run"])
    assert exit_info.value.code == 2 and "--pseudo-expert" in capsys.readouterr().err
    assert not out.exists()


def test_a_record_trained_with_another_config_is_refused_not_skipped(tmp_path, capsys):
    from lcgym_algos.bench.runner import StaleRecordError, job_config

    path, out = tmp_path / "test.toml", tmp_path / "bench"
    path.write_text(PROTOCOL)
    (job,) = make_jobs(["boxclose"], ["bc"], [0], str(path), str(out))
    recorded = job_config(job)
    assert recorded["policy"] == "mlp"  # a field added after the record, at its default
    recorded.pop("policy")
    recorded["checkpoint_every"] = 0  # run mechanics: not a change of what was learned
    # a record from before bc lost its critique settings (run settings flat, as now)
    recorded.update(critic=None, lc_weight=0.0, recompute_expert_loss=False, lc_group=16)
    job.record_path.parent.mkdir(parents=True)
    job.record_path.write_text(json.dumps({"config": recorded}))
    assert make_jobs(["boxclose"], ["bc"], [0], str(path), str(out)) == []
    recorded.pop("hidden")  # added after the record, but the protocol sets it: [16] ≠ default
    job.record_path.write_text(json.dumps({"config": recorded}))
    with pytest.raises(
        StaleRecordError, match=r"hidden: \(absent, default \(256, 256\)\) -> \(16,\)"
    ):
        make_jobs(["boxclose"], ["bc"], [0], str(path), str(out))
    recorded["hidden"] = [16]
    job.record_path.write_text(json.dumps({"config": recorded}))
    path.write_text(
        PROTOCOL.replace(
            "steps = 8\nhidden = [16]\n[algos.lc", "steps = 9\nhidden = [16]\n[algos.lc"
        )
    )
    with pytest.raises(StaleRecordError, match=r"seed0\.json \(steps: 8 -> 9\)"):
        make_jobs(["boxclose"], ["bc"], [0], str(path), str(out))
    argv = ["run", "--tasks", "boxclose", "--algos", "bc", "--num-seeds", "1", "--dry-run"]
    with pytest.raises(SystemExit) as exit_:
        bench_main([*argv, "--protocol", str(path), "--out", str(out)])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and err.count("\n") == 1 and "steps: 8 -> 9" in err


def test_a_record_trained_on_another_dataset_version_is_refused_not_skipped(tmp_path):
    """A record names its datasets: one from an older version (or another partition) is stale,
    however equal its config."""
    from lcgym_algos.bench.runner import StaleRecordError, job_config

    path, out = tmp_path / "test.toml", tmp_path / "bench"
    path.write_text(PROTOCOL)
    (job,) = make_jobs(["boxclose"], ["bc"], [0], str(path), str(out), pseudo_experts=[5])
    current = {kind: {"id": job.dataset_id(kind)} for kind in ("expert", "general")}
    partition = {"id": job.dataset_id("general").replace("general", "pseudo-expert-n5")}
    record = {"config": job_config(job), "datasets": current, "pseudo_expert": partition}
    job.record_path.parent.mkdir(parents=True)
    job.record_path.write_text(json.dumps(record))
    argv = (["boxclose"], ["bc"], [0], str(path), str(out))
    assert make_jobs(*argv, pseudo_experts=[5]) == []
    old = current["general"]["id"].rsplit("-v", 1)[0] + "-v0"
    record["datasets"] = {**current, "general": {"id": old}}
    job.record_path.write_text(json.dumps(record))
    with pytest.raises(StaleRecordError, match=rf"datasets\.general: {old} -> "):
        make_jobs(*argv, pseudo_experts=[5])
    record.update(datasets=current, pseudo_expert={"id": "lcgym/boxclose/pseudo-expert-n5-v0"})
    job.record_path.write_text(json.dumps(record))
    with pytest.raises(StaleRecordError, match=r"datasets\.pseudo_expert: .*-n5-v0 -> "):
        make_jobs(*argv, pseudo_experts=[5])


def test_pages_of_a_superseded_protocol_carry_a_banner(tmp_path, capsys):
    """``cpu`` names ``cpu-v2`` as its successor: its written table says so on top."""
    from pathlib import Path

    from lcgym_algos.bench.runner import load_protocol

    committed = Path(__file__).resolve().parents[2] / "docs" / "results"
    assert load_protocol("cpu").superseded_by == "cpu-v2"
    assert load_protocol("cpu-v2").superseded_by is None
    page = tmp_path / "table_cpu.md"
    argv = ["table", "--protocol", "cpu", "--out", str(committed / "bench"), "--write", str(page)]
    assert bench_main(argv) == 0
    assert "superseded by 'cpu-v2'" in capsys.readouterr().err
    lines = page.read_text().split("\n")
    assert lines[2].startswith("> **Superseded by protocol `cpu-v2`.**")
    for name in ("table_cpu.md", "lambda.md", "dp_recipe.md", "diagnostics_boxclose.md"):
        assert "Superseded by protocol `cpu-v2`" in (committed / name).read_text(), name


def test_pseudo_expert_runs_keep_their_records_apart_and_share_the_critic_cache(
    tiny_root, tmp_path, protocol_file, capsys
):
    from lcgym.data import pseudo_expert_id
    from lcgym.data.verify import read_metadata
    from lcgym_algos.bench.report import load_mixed_records
    from lcgym_algos.bench.runner import ensure_pseudo_expert

    out, protocol = str(tmp_path / "bench"), str(protocol_file)
    with pytest.raises(ValueError, match="no expert fractions"):
        make_jobs(["boxclose"], ["bc"], [0], protocol, out, pseudo_experts=[2],
                  expert_fractions=[0.5])  # fmt: skip
    with pytest.raises(ValueError, match="whole number"):
        make_jobs(["boxclose"], ["bc"], [0], protocol, out, pseudo_experts=[0])
    main_runs = make_jobs(["boxclose"], ["lc-bc-reward"], [0], protocol, out, str(tiny_root))
    jobs = make_jobs(
        ["boxclose"], ["bc", "lc-bc-reward"], range(2), protocol, out, str(tiny_root),
        pseudo_experts=[2],
    )  # fmt: skip
    assert len(jobs) == 4 and all("pseudo-expert-n2" in str(j.record_path) for j in jobs)
    (normal,) = run_local(main_runs, workers=1)
    records = run_local(jobs, workers=1)
    partition = pseudo_expert_id("lcgym/boxclose/general-v2", 2)
    assert ensure_pseudo_expert("boxclose", 2, str(tiny_root)) == partition  # found, not rebuilt
    block = read_metadata(partition, tiny_root)["lcgym"]
    assert len(load_records(out, protocol)) == 1  # the main table: the normal run only
    mixed = load_mixed_records(out, protocol)
    assert len(mixed) == 4 and {r["pseudo_expert"]["id"] for r in mixed} == {partition}
    assert {r["pseudo_expert"]["expert_accuracy"] for r in mixed} == {
        block["partition"]["expert_accuracy"]
    }
    assert {r["expert_episodes"] for r in mixed} == {block["episodes"]}
    # the critic trains on D_G, which N does not change: the normal run's cache entry, reused
    lc = [r for r in records if r["algo"] == "lc-bc-reward"]
    assert {r["critic"]["file"] for r in lc} == {normal["critic"]["file"]}
    assert all(r["critic"]["reused"] for r in lc)
    assert bench_main(["table", "--kind", "mixed", "--protocol", protocol, "--out", out]) == 0
    text = capsys.readouterr().out
    assert "| boxclose | 2 |" in text and "(32.9%)" in text and "50.0 ± 4.0" in text
    assert "boxclose N=2 | lc-bc-reward − bc | 2 |" in text
    with pytest.raises(SystemExit) as exit_info:
        bench_main(["table", "--kind", "mixed", "--protocol", protocol, "--out", str(tmp_path)])
    assert exit_info.value.code == 2 and "no pseudo-expert records" in capsys.readouterr().err


def test_runs_on_a_tagged_d_g_with_stream_runs_use_its_partition_critics_and_folders(
    tiny_root, tmp_path, protocol_file, capsys
):
    from lcgym.data import pseudo_expert_id
    from lcgym.data.subset import subset_dataset
    from lcgym.data.verify import read_metadata
    from lcgym_algos.bench.report import load_mixed_records

    out, protocol = str(tmp_path / "bench"), str(protocol_file)
    general = get_task("boxclose").dataset_id("general")
    argv = (["boxclose"], ["lc-bc-reward"], [0], protocol, out, str(tiny_root))
    for kwargs, message in [
        ({"pseudo_expert_span": "stream"}, "needs pseudo-expert runs"),
        ({"pseudo_experts": [2], "pseudo_expert_span": "all"}, "span must be one of"),
        ({"pseudo_experts": [2], "general_tag": "a b"}, "tag"),
        ({"pseudo_experts": [2], "general_tag": "x", "label_rule": "strict"}, "paper's label"),
    ]:
        with pytest.raises(ValueError, match=message):
            make_jobs(*argv, **kwargs)
    bench = ["run", "--protocol", protocol, "--tasks", "boxclose", "--algos", "bc", "--out", out]
    bench += ["--root", str(tiny_root), "--pseudo-expert", "2", "--general-tag", "nosuch"]
    with pytest.raises(SystemExit) as exit_info:
        bench_main(bench)
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "general-nosuch-v2" in err and "lcgym subset" in err
    names = read_metadata(general, tiny_root)["lcgym"]["behaviours"]
    subset_dataset(general, [names[0], names[-1]], general.replace("-v", "-ends-v"), tiny_root)
    (default,) = make_jobs(*argv, pseudo_experts=[2])
    (job,) = make_jobs(*argv, pseudo_experts=[2], general_tag="ends", pseudo_expert_span="stream")
    assert job.dataset_id("general") == general.replace("-v", "-ends-v")
    assert job.dataset_id("expert") == default.dataset_id("expert")
    assert job.record_path.parts[-3:] == ("general-ends", "pseudo-expert-stream-n2", "seed0.json")
    (first,), (record,) = run_local([default], workers=1), run_local([job], workers=1)
    partition = pseudo_expert_id(job.dataset_id("general"), 2, "stream")
    assert record["pseudo_expert"] == {**record["pseudo_expert"], "id": partition, "span": "stream"}
    assert record["datasets"]["general"]["id"] == job.dataset_id("general")
    assert read_metadata(partition, tiny_root)["lcgym"]["source"] == job.dataset_id("general")
    assert record["critic"]["file"] != first["critic"]["file"]  # its own D_G, its own critic
    assert not make_jobs(*argv, pseudo_experts=[2], general_tag="ends", pseudo_expert_span="stream")
    assert len(load_mixed_records(out, protocol)) == 2
    assert bench_main(["table", "--kind", "mixed", "--protocol", protocol, "--out", out]) == 0
    text = capsys.readouterr().out
    assert "| boxclose (general-ends-v2, stream runs) | 2 |" in text
    assert "- boxclose (general-ends-v2, stream runs) lc-bc-reward: `reward-" in text
    assert "| boxclose | 2 |" in text


def test_the_mixed_table_pairs_within_each_task_and_n_beside_the_paper():
    from lcgym_algos.bench.report import mixed_table, select_kind

    records = [
        {
            "task": "sweep",
            "algo": a,
            "seed": s,
            "success": v + 0.1 * s,
            "critic": None,
            "pseudo_expert": {"n": n, "expert_accuracy": 0.25},
        }
        for n in (2, 10)
        for a, v in [("bc", 0.5), ("lc-bc", 0.7), ("cql", 0.1)]
        for s in range(3)
    ]
    chosen = select_kind(records, "mixed")
    assert {r["algo"] for r in chosen} == {"bc", "lc-bc"}  # Table 4's rows: the registry's
    text = mixed_table(chosen)
    assert "| sweep | 2 | 25.0% (22.7%) | bc | 3 | 60.0 ± 8.2 | 53.3 ± 8.1 |" in text
    assert "| sweep | 10 | 25.0% (84.3%) | lc-bc | 3 | 80.0 ± 8.2 | 88.0 ± 5.3 |" in text
    assert "sweep N=2 | lc-bc − bc | 3 | +20.0" in text and "sweep N=10 | lc-bc − bc" in text
    assert "Critic cache entries" not in text  # no record names a critic
    assert "Wall time" not in text  # nor its wall time
    for record in chosen:
        record["wall_time_s"] = 600.0
    assert "Wall time: 2.00 core-hours (bc 3600 s / 6 runs, lc-bc 3600 s / 6 runs)." in mixed_table(
        chosen
    )
    for record in chosen:
        if record["algo"] == "lc-bc":
            n, name = record["pseudo_expert"]["n"], "captioner-aa" if record["seed"] else "c-bb"
            record["critic"] = {"file": f"/cache/sweep/{name if n == 10 else 'captioner-aa'}.pt"}
    assert "- sweep lc-bc: `c-bb` (N = 10); `captioner-aa` (N = 2, 10)" in mixed_table(chosen)


def test_label_rule_runs_train_on_relabelled_datasets_with_their_own_critics(
    tiny_root, tmp_path, protocol_file, capsys
):
    from lcgym.data.relabel import relabel_critiques
    from lcgym.data.verify import read_episodes, read_metadata
    from lcgym_algos.bench.runner import ensure_relabelled

    out, protocol = str(tmp_path / "bench"), str(protocol_file)
    with pytest.raises(ValueError, match="no label rule 'nosuch'; its rules: paper, strict"):
        make_jobs(["boxclose"], ["bc"], [0], protocol, out, label_rule="nosuch")
    paper = make_jobs(["boxclose"], ["lc-bc-reward"], [0], protocol, out, str(tiny_root))
    strict = make_jobs(
        ["boxclose"], ["lc-bc-reward"], [0], protocol, out, str(tiny_root), label_rule="strict"
    )
    assert "rule-strict" in str(strict[0].record_path) and paper[0].record_path.parent.name == (
        "lc-bc-reward"
    )
    ids = ensure_relabelled("boxclose", "strict", str(tiny_root))
    general = get_task("boxclose").dataset_id("general")
    assert ids["general"] == general.replace("general-", "general-strict-")
    assert read_metadata(ids["general"], tiny_root)["lcgym"]["labels"]["rule"] == "strict"
    _, relabelled, _ = read_episodes(ids["general"], tiny_root)
    _, source, _ = read_episodes(general, tiny_root)
    assert [c.text for c in relabel_critiques("boxclose", source[0], rule="strict")] == (
        relabelled[0].labels
    )
    assert any(a.labels != b.labels for a, b in zip(source, relabelled, strict=True))
    (p,) = run_local(paper, workers=1)
    (s,) = run_local(strict, workers=1)
    assert s["label_rule"] == "strict" and p["label_rule"] == "paper"
    assert s["datasets"]["general"]["id"] == ids["general"]
    assert s["critic"]["file"] != p["critic"]["file"]  # the critic learns the rule's labels
    assert ensure_relabelled("boxclose", "strict", str(tiny_root)) == ids  # found, not rewritten
    argv = ["run", "--protocol", protocol, "--out", out, "--root", str(tiny_root)]
    with pytest.raises(SystemExit) as exit_info:
        bench_main([*argv, "--tasks", "boxclose", "--algos", "bc", "--label-rule", "x"])
    assert exit_info.value.code == 2 and "no label rule 'x'" in capsys.readouterr().err


def test_runs_of_different_critics_go_first_then_the_rest(tmp_path, monkeypatch):
    """One job per (learner, bench folder, label rule) leads, so parallel workers train
    different critics; the rest follow in their order."""
    import lcgym_algos.bench.runner as runner

    path = tmp_path / "test.toml"
    path.write_text(PROTOCOL)
    jobs = []
    for folder in ("a", "b"):
        jobs += make_jobs(["boxclose"], ["bc", "lc-bc-reward"], [0, 1, 2], str(path),
                          str(tmp_path / folder))  # fmt: skip
    batches = []
    monkeypatch.setattr(runner, "run_local", lambda batch, workers: batches.append(batch) or [])
    runner.run_critics_first(jobs, 2)
    leading, rest = batches
    assert [(j.out[-1], j.algo, j.seed) for j in leading] == [
        ("a", "bc", 0), ("a", "lc-bc-reward", 0), ("b", "bc", 0), ("b", "lc-bc-reward", 0)
    ]  # fmt: skip
    assert sorted(leading + rest, key=jobs.index) == jobs and len(rest) == 8


def test_records_and_checkpoints_in_the_tree_do_not_make_it_dirty_code_does():
    from lcgym_algos.bench.runner import _is_code_change

    assert _is_code_change(" M lcgym_algos/bc.py") and _is_code_change("A  docs/results/x.json")
    assert _is_code_change("?? lcgym_algos/new_learner.py")
    assert _is_code_change('?? "lcgym_algos/configs/a task.toml"')
    assert not _is_code_change("?? docs/results/mixed/records/cpu-v2/boxclose/bc/seed0.json")
    assert not _is_code_change("?? runs/bench/records/cpu-v2/boxclose/bc/seed0.ckpt/checkpoint.pt")
