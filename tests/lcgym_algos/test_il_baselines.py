"""The paper's imitation baselines learn on tiny data and log the diagnostics they are known
for (the fit / save / load / resume contract is in test_learners.py, for every learner)."""

import pytest
import torch

from lcgym_algos import learner_spec, make_learner


def _trained(name, tiny_data, steps, seed=0, **extra):
    expert, general = tiny_data
    overrides = {**learner_spec(name).tiny, "seed": seed, **extra}
    learner = make_learner(name, task="boxclose", device="cpu", log_every=10, **overrides)
    untrained_error = None
    history = []
    if steps:
        learner.fit(expert, general, steps=1, progress=False)
        untrained_error = _action_error(learner, expert)
        learner = make_learner(name, task="boxclose", device="cpu", log_every=10, **overrides)
        history = learner.fit(expert, general, steps=steps, progress=False)
    return learner, history, untrained_error


def _action_error(learner, expert):
    """Mean L2 distance (normalised units) of the policy's action to D_E's actions."""
    predicted = torch.as_tensor(learner.predict(expert.obs.numpy()))
    scale = learner.normalizer
    return float((scale.action(predicted) - scale.action(expert.action)).norm(dim=-1).mean())


@pytest.mark.parametrize(
    ("name", "ratio"),
    # each bound sits above the spread over 5 seeds × 3 numerics settings (make test-outcomes):
    # the BC-family baselines reach 0.04–0.29 in 300 updates, LPB-Offline's diffusion
    # policy 0.55–0.72
    [("dwbc", 0.6), ("demodice", 0.6), ("ilid", 0.6), ("lpb-offline", 0.9)],
)
def test_each_baseline_moves_its_actions_to_the_experts(name, ratio, tiny_data, outcome):
    learner, _, before = _trained(name, tiny_data, 300, outcome.seed)
    after = _action_error(learner, tiny_data[0])
    outcome.below(after / before, ratio, "action error to D_E after / after 1 update")


def test_dwbc_discriminator_separates_expert_from_other_steps(tiny_data, outcome):
    _, history, _ = _trained("dwbc", tiny_data, 300, outcome.seed)
    last = history[-1]
    gap = last["d_general_expert"] - last["d_general_other"]
    outcome.above(gap, 0.05, "d(expert steps of D_G) − d(other steps)")
    assert {"d_accuracy", "d_base_rate"} <= set(last)


def test_demodice_weights_expert_steps_above_the_others(tiny_data, outcome):
    _, history, _ = _trained("demodice", tiny_data, 300, outcome.seed)
    late = history[-5:]
    expert = sum(r["w_expert"] for r in late) / len(late)
    other = sum(r["w_other"] for r in late) / len(late)
    outcome.above(expert - other, 0.0, "mean weight of expert steps − of the others")


def test_ilid_selects_mostly_expert_steps(tiny_data, outcome):
    learner, history, _ = _trained(
        "ilid", tiny_data, 20, outcome.seed, disc_steps=300, threshold=0.6
    )
    selection = learner.selection
    assert 0 < selection["selected_share"] < 1
    lift = selection["selected_expert_share"] - selection["general_expert_share"]
    outcome.above(lift, 0.0, "expert share of the selection − of D_G")
    assert history[-1]["selected_share"] == selection["selected_share"]


def test_ilid_rollback_weights_decay_before_each_selected_step():
    from lcgym_algos.ilid import rollback_weights

    episode = torch.tensor([0, 0, 0, 0, 1, 1, 1])
    selected = torch.tensor([False, False, False, True, False, False, True])
    weights = rollback_weights(selected, episode, rollback=2, decay=0.5)
    assert weights.tolist() == [0.0, 0.25, 0.5, 1.0, 0.25, 0.5, 1.0]


@pytest.mark.parametrize("optimizer", ["adam", "sgd"])
def test_lpb_refinement_pulls_predicted_states_toward_the_experts(optimizer, tiny_data, outcome):
    learner, _, _ = _trained(
        "lpb-offline", tiny_data, 200, outcome.seed, refine_optimizer=optimizer
    )
    expert = tiny_data[0]
    obs = learner.normalizer.obs(expert.obs[:32])[:, None]
    refined = learner.plan(obs)[:, 0]
    learner.config.refine_steps = 0
    plain = learner.plan(obs)[:, 0]
    dynamics = learner.dynamics
    with torch.no_grad():
        gap_refined = dynamics.barrier(dynamics(obs[:, -1], refined)).mean()
        gap_plain = dynamics.barrier(dynamics(obs[:, -1], plain)).mean()
    outcome.below(gap_refined / gap_plain, 1.0, "barrier of refined / plain plans")


def test_lpb_refuses_an_unknown_refinement_optimizer(tiny_data):
    with pytest.raises(ValueError, match="refine_optimizer='lbfgs': must be one of"):
        _trained("lpb-offline", tiny_data, 1, refine_optimizer="lbfgs")


def test_demodice_keeps_nu_of_terminal_states_in_line(tiny_data, outcome):
    """The absorbing loop of a terminal state stops ν(s_T) from falling without bound (s_T is
    never a step's s), which made success terminations look costly."""
    learner, _, _ = _trained("demodice", tiny_data, 300, outcome.seed)
    general = tiny_data[1]
    terminal = general.terminals.bool()
    assert terminal.any()
    with torch.no_grad():
        obs = learner.normalizer.obs(general.obs[terminal])
        after = learner.normalizer.obs(general.next_obs[terminal])
        drop = float(learner.nu(obs).mean() - learner.nu(after).mean())
    outcome.below(drop, 1.0, "ν(s_T) − ν(absorbing successor)")


def test_ilid_discriminator_stage_resumes_mid_stage_and_is_skipped_once_trained(
    tiny_data, tmp_path, monkeypatch
):
    from lcgym_algos.ilid import DiscriminatorFit
    from lcgym_algos.train_log import TrainLogger

    expert, general = tiny_data
    overrides = {**learner_spec("ilid").tiny, "disc_steps": 30, "checkpoint_every": 10}

    def make():
        return make_learner("ilid", task="boxclose", device="cpu", steps=4, **overrides)

    straight = make()
    straight.fit(expert, general, logger=TrainLogger(tmp_path / "log", False), progress=False)
    rows = (tmp_path / "log" / "discriminator" / "log.csv").read_text().splitlines()
    assert rows[0] == "step,discriminator_loss,lr,time" and rows[-1].startswith("30,")

    class Killed(Exception):
        pass

    update, calls = DiscriminatorFit.update, []

    def dying(self):  # killed during its 25th update: the checkpoint holds update 20
        calls.append(1)
        if len(calls) == 25:
            raise Killed
        return update(self)

    monkeypatch.setattr(DiscriminatorFit, "update", dying)
    with pytest.raises(Killed):
        make().fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    calls.clear()
    monkeypatch.setattr(DiscriminatorFit, "update", lambda self: calls.append(1) or update(self))
    resumed = make()
    resumed.fit(expert, general, checkpoint_dir=tmp_path, progress=False)
    assert len(calls) == 10  # updates 21-30 only
    for key, module in straight.modules().items():
        for name, value in module.state_dict().items():
            assert torch.equal(value, resumed.modules()[key].state_dict()[name]), (key, name)
    assert resumed.selection == straight.selection

    # a trained discriminator (fitted, or loaded with the learner) is not trained again
    assert resumed.stages_before_policy(expert, general, None) == []
