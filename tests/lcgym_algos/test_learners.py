"""Every registered learner: fits on tiny data with a falling loss; save → load → same
predictions; a checkpointed run resumes to the uninterrupted one."""

import json

import numpy as np
import pytest
import torch

from lcgym_algos import (
    UnknownLearnerError,
    available_learners,
    evaluate,
    learner_spec,
    learner_specs,
    load_learner,
    make_learner,
)
from lcgym_algos.api import UncheckedModelWarning
from lcgym_algos.config import CONFIG_VERSION, critic_of
from lcgym_algos.train_log import TrainLogger

ALGOS = available_learners()
IL_BASELINES = ("dwbc", "demodice", "ilid", "lpb-offline")


def tiny(name, **extra):
    overrides = {**learner_spec(name).tiny, **extra}
    return make_learner(name, task="boxclose", device="cpu", log_every=5, **overrides)


def test_the_paper_learners_are_registered_with_metadata():
    for family in ("BC", "DP"):  # {BC, DP} × {none, captioner, reward, classifier}
        critics = {
            getattr(critic_of(make_learner(s.name).config), "kind", None)
            for s in learner_specs(family)
        }
        assert critics == {None, "captioner", "reward", "classifier"}
    for name in ALGOS:
        spec = learner_spec(name)
        assert spec.tiny, f"{name} registers no tiny config"
        if critic_of(make_learner(name).config) is not None:
            assert "general" in spec.data
        elif name in IL_BASELINES:  # each learns from D_G as well as D_E
            assert {"general", "dataset"} & set(spec.data) and "expert" in spec.data
        elif "offline-rl" in spec.tables and "il" not in spec.tables:  # TD learning on D_G
            assert "dataset" in spec.data
        else:
            assert spec.data == ("expert",)
    assert {learner_spec(n).family for n in IL_BASELINES} == {"BC", "DP"}


def test_every_pairing_the_registry_declares_names_a_registered_learner():
    for spec in learner_specs():
        assert spec.imitation_loss, f"{spec.name} declares no imitation_loss"
        named = [spec.baseline, spec.offline_rl_baseline, *spec.rivals]
        for other in filter(None, named):
            assert other in ALGOS, f"{spec.name} is paired against unregistered {other!r}"
        if spec.tables == ("offline-rl",):  # a Table 3 row beside the LC learners
            assert spec.offline_rl_baseline in ALGOS, spec.name


def test_a_learner_without_the_metadata_gets_a_clear_error(monkeypatch):
    import lcgym_algos.registry as registry
    from lcgym_algos.bc import BCConfig, BCLearner

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    spec = registry.register_learner("plain-bc", BCLearner, BCConfig)
    with pytest.raises(ValueError, match="'plain-bc' declares no imitation_loss"):
        spec.require("imitation_loss")
    with pytest.raises(ValueError, match="'self-bc' is paired against itself"):
        registry.register_learner("self-bc", BCLearner, BCConfig, baseline="self-bc")


@pytest.mark.parametrize("name", ALGOS)
def test_fit_lowers_the_loss_and_save_load_keeps_predictions(name, tiny_data, tmp_path, outcome):
    expert, general = tiny_data
    learner = tiny(name, steps=80, seed=outcome.seed)
    history = learner.fit(expert, general, progress=False)
    primary = learner_spec(name).require("imitation_loss")  # L_LC and discriminators may rise
    losses = [row[primary] for row in history]
    drop = (np.mean(losses[-4:]) - np.mean(losses[:4])) / abs(np.mean(losses[:4]))
    outcome.below(drop, 0.0, f"relative change of {primary}, last 4 rows vs first 4")
    if name.startswith("lc-"):
        assert "lc" in history[-1] and learner.critic is not None
    learner.save(tmp_path / "model")
    loaded = load_learner(tmp_path / "model")
    obs = expert.obs[:5].numpy()
    np.testing.assert_allclose(loaded.predict(obs), learner.predict(obs), rtol=1e-5, atol=1e-6)
    single = loaded.predict(obs[0])
    assert single.shape == (4,)
    # a batch of one takes other kernels than a batch of five: rounding, which a diffusion
    # policy's sampling steps amplify to ~3e-5 (measured over seeds and numerics settings)
    np.testing.assert_allclose(single, loaded.predict(obs)[0], rtol=1e-4, atol=1e-4)
    assert loaded.config == learner.config


@pytest.mark.parametrize("name", ALGOS)
def test_checkpoint_resume_matches_an_uninterrupted_run(name, tiny_data, tmp_path):
    expert, general = tiny_data
    straight = tiny(name, steps=12)
    straight.fit(expert, general, progress=False)
    first = tiny(name, steps=12, checkpoint_every=6)
    first.fit(expert, general, steps=6, checkpoint_dir=tmp_path, progress=False)
    resumed = tiny(name, steps=12, checkpoint_every=6)
    resumed.fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    assert resumed.step == 12
    rows = {row["step"]: {k: v for k, v in row.items() if k != "time"} for row in resumed.history}
    for row in straight.history:  # the resumed log also holds the row of the interruption
        assert rows[row["step"]] == {k: v for k, v in row.items() if k != "time"}
    for key, module in straight.modules().items():
        other = resumed.modules()[key].state_dict()
        for param, value in module.state_dict().items():
            assert torch.equal(value, other[param]), f"{name}: {key}.{param} differs after resume"


def test_logs_go_to_csv_and_tensorboard(tiny_data, tmp_path):
    expert, general = tiny_data
    logger = TrainLogger(tmp_path)
    learner = tiny("bc", steps=12)
    learner.fit(
        expert, general, logger=logger, progress=False, evaluator=lambda lrn: {"success": 0.5}
    )
    logger.close()
    lines = (tmp_path / "log.csv").read_text().splitlines()
    assert lines[0].startswith("step,loss") and "success" in lines[0]
    assert len(lines) == 1 + 3  # steps 5, 10, 12
    assert any((tmp_path / "tb").iterdir())


def test_evaluation_records(tiny_data):
    expert, general = tiny_data
    learner = tiny("dp", steps=2, action_horizon=2)
    learner.fit(expert, general, progress=False)
    records = evaluate(learner, episodes=3, n_envs=2)
    assert [r.seed for r in records] == [10**9, 10**9 + 1, 10**9 + 2]


def test_clear_errors(tiny_data, tmp_path):
    expert, general = tiny_data
    with pytest.raises(UnknownLearnerError, match=r"unknown algorithm 'lc-xx'.*lc-bc"):
        make_learner("lc-xx")
    with pytest.raises(ValueError, match="has no field 'hiden'"):
        make_learner("bc", hiden=(3,))
    sweep = make_learner("bc", task="sweep", device="cpu")
    with pytest.raises(ValueError, match="configured for task 'sweep'"):
        sweep.fit(expert, general, steps=1, progress=False)
    bad = type(expert)(**{**expert.__dict__, "action": expert.action.clone()})
    bad.action[:] = float("nan")
    with pytest.raises(FloatingPointError, match="NaN or inf in a training batch"):
        tiny("bc").fit(bad, general, steps=1, progress=False)
    learner = tiny("bc", steps=1)
    learner.fit(expert, general, progress=False)
    with pytest.raises(ValueError, match=r"shape \(9,\) or \(B, 9\)"):
        learner.predict(np.zeros(5))
    learner.save(tmp_path / "old")
    meta = json.loads((tmp_path / "old" / "config.json").read_text())
    meta["config_version"] = CONFIG_VERSION + 1
    (tmp_path / "old" / "config.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="config version"):
        load_learner(tmp_path / "old")


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"critic.kind": "nosuch"}, r"critic.kind='nosuch'.*kinds: captioner, classifier, reward"),
        ({"critic.backbone": "nosuch"}, r"critic.backbone='nosuch': not 'tiny' or 'smollm2-135m'"),
        ({"critic.backbone": "org/no-model"}, r"critic.backbone='org/no-model'.*nothing is down"),
        ({"device": "cuda"}, r"device='cuda': this machine has 0 CUDA device\(s\)"),
        ({"device": "gpu"}, r"device='gpu': not a device"),
    ],
)
def test_bad_configs_are_refused_when_the_learner_is_made(overrides, message, monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)  # a CPU-only machine
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # a lookup that tried the network would fail
    with pytest.raises(ValueError, match=message):
        make_learner("lc-bc", **overrides)


def test_saved_weights_are_verified_and_round_trip_bit_for_bit(tiny_data, tmp_path):
    expert, general = tiny_data
    bc, dp = tiny("bc", steps=1), tiny("dp", steps=1)
    bc.fit(expert, general, progress=False)
    dp.fit(expert, general, progress=False)
    model = bc.save(tmp_path / "bc")
    loaded = load_learner(model)
    saved = {k: m.state_dict() for k, m in bc.modules().items()}
    for key, module in loaded.modules().items():
        assert all(torch.equal(v, saved[key][p]) for p, v in module.state_dict().items())
    obs = expert.obs[:5].numpy()
    assert np.array_equal(loaded.predict(obs), bc.predict(obs))

    with pytest.raises(ValueError, match="weights of learner 'dp' cannot load into 'bc'"):
        tiny("bc").load_state(dp.state())
    weights = (model / "model.pt").read_bytes()
    (model / "model.pt").write_bytes(dp.save(tmp_path / "dp").joinpath("model.pt").read_bytes())
    with pytest.raises(ValueError, match="does not match the sha256"):  # checked before unpickling
        load_learner(model)
    flipped = bytearray(weights)
    first = next(iter(saved["policy"].values())).numpy().tobytes()[:16]
    flipped[weights.index(first)] ^= 0xFF  # a weight's bytes: it still unpickles
    (model / "model.pt").write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="does not match the sha256 recorded at save time"):
        load_learner(model)

    (model / "model.pt").write_bytes(weights)
    meta = json.loads((model / "config.json").read_text())
    (model / "config.json").write_text(json.dumps([meta]))
    with pytest.raises(ValueError, match=r"not written by Learner.save \(a JSON list"):
        load_learner(model)
    del meta["model_sha256"]  # a save from before checksums: loads, unverified, with a warning
    (model / "config.json").write_text(json.dumps(meta))
    with pytest.warns(UncheckedModelWarning, match="saved before checksums"):
        assert np.array_equal(load_learner(model).predict(obs), bc.predict(obs))


def test_third_party_learner_via_entry_point(monkeypatch):
    import lcgym_algos.registry as registry
    from lcgym_algos.bc import BCConfig, BCLearner

    class Plugin:
        def load(self):
            return lambda: registry.register_learner(
                "my-bc", BCLearner, lambda: BCConfig(hidden=(8,))
            )

    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    monkeypatch.setattr(
        registry,
        "entry_points",
        lambda group: [Plugin()] if group == registry.ENTRY_POINT_GROUP else [],
    )
    assert "my-bc" in available_learners()
    assert make_learner("my-bc").config.hidden == (8,)


def test_critic_stream_is_separate_so_runs_are_paired_and_cache_independent(tiny_data):
    expert, general = tiny_data
    shared = {"task": "boxclose", "device": "cpu", "steps": 20, "hidden": (32, 32), "lr": 1e-3}
    shared |= {"batch_size": 32}
    critic = {"critic.hidden": (16,), "critic.steps": 10}

    def trained(name, critic_from=None, **extra):
        learner = make_learner(name, **shared, **extra)
        learner.critic = critic_from
        learner.fit(expert, general, progress=False)
        return learner

    def same_policy(a, b):
        pairs = zip(a.policy.parameters(), b.policy.parameters(), strict=True)
        return all(torch.equal(x, y) for x, y in pairs)

    bc = trained("bc")
    silent = trained("lc-bc-classifier", lc_weight=0.0, **critic)
    assert same_policy(bc, silent)  # λ = 0: BC of the same seed (init and batches untouched)
    fresh = trained("lc-bc-classifier", lc_weight=0.5, **critic)
    cached = trained("lc-bc-classifier", critic_from=silent.critic, lc_weight=0.5, **critic)
    assert same_policy(fresh, cached)  # a loaded critic gives the same run as a trained one
    assert not same_policy(bc, fresh)  # λ > 0 does change the policy


def test_a_model_saved_before_the_configs_were_split_still_loads(tiny_data, tmp_path):
    expert, general = tiny_data
    learner = tiny("bc", steps=2)
    learner.fit(expert, general, progress=False)
    learner.save(tmp_path / "m")
    meta = json.loads((tmp_path / "m" / "config.json").read_text())
    old = {"critic": None, "lc_weight": 0.0, "recompute_expert_loss": False, "lc_group": 16}
    meta["config"] = {**meta["config"], **old, "lc_microbatches": 0}  # the old flat layout
    (tmp_path / "m" / "config.json").write_text(json.dumps(meta))
    loaded = load_learner(tmp_path / "m")
    assert loaded.run.steps == 2 and loaded.run.log_every == 5
    obs = expert.obs[:3].numpy()
    np.testing.assert_array_equal(loaded.predict(obs), learner.predict(obs))
