"""The paper's ablations as critic fields: components, shuffled labels, an expert-only
critic, the captioner's fine-tuning regime; what each changes, refusals, cache keys."""

import dataclasses

import pytest
import torch

from lcgym.core.task import get_task
from lcgym_algos import learner_spec, make_learner
from lcgym_algos.bench.runner import Job, critic_path
from lcgym_algos.cli import train_main
from lcgym_algos.config import critic_of
from lcgym_algos.critics import CaptionerConfig, ClassifierConfig, RewardConfig, make_critic
from lcgym_algos.critics.base import SHUFFLE_STREAM, cache_fields, critic_data, label_texts
from lcgym_algos.data import Normalizer
from lcgym_algos.loop import critic_fit
from lcgym_algos.sampling import stream_seed


def captioner(small_captioner, **fields):
    return CaptionerConfig(**{**small_captioner, **fields})


def parts_of(schema, text):
    return "".join(component for component, _, _ in schema._fragments_of(text))


@pytest.mark.parametrize("components", ["T", "A", "M", "TA", "TM", "AM"])
def test_restricted_labels_hold_only_the_chosen_parts(tiny_data, components):
    _, general = tiny_data
    schema = get_task("boxclose").schema
    config = ClassifierConfig(components=components)
    for full, cut in zip(general.labels, label_texts(config, general), strict=True):
        wanted = "".join(c for c in parts_of(schema, full) if c in components)
        assert parts_of(schema, cut) == wanted if cut else wanted == ""
        assert cut[:1] == cut[:1].upper()
    assert label_texts(ClassifierConfig(), general) is general.labels


def test_captioner_trains_on_and_scores_the_chosen_parts(tiny_data, small_captioner):
    expert, general = tiny_data
    overrides = {**learner_spec("lc-bc").tiny, "critic.components": "A"}
    learner = make_learner("lc-bc", task="boxclose", steps=2, **overrides)
    config = critic_of(learner.config)
    learner.fit(expert, general, steps=2, progress=False)
    critic, schema = learner.critic, get_task("boxclose").schema
    decode = critic.tokenizer.batch_decode
    fit = critic_fit(learner, expert, general)
    trained = decode(fit.critic.targets(fit.data)["ids"], skip_special_tokens=True)
    scored = decode(learner.critique.targets["ids"], skip_special_tokens=True)
    for texts in (trained, scored):
        assert {parts_of(schema, t.strip()) for t in texts} == {"A"}
    assert [t.strip() for t in scored] == label_texts(config, expert)


def test_classifier_and_reward_components(tiny_data):
    _, general = tiny_data
    generator = torch.Generator().manual_seed(0)
    full = make_critic(ClassifierConfig(hidden=(8,)), "boxclose", [], generator)
    only_a = make_critic(ClassifierConfig(hidden=(8,), components="A"), "boxclose", [], generator)
    only_a.load_state_dict(full.state_dict())
    head = general.subset(torch.arange(len(general)) < 8)
    logits = only_a.logits(head.obs, head.action)
    expected = torch.nn.functional.cross_entropy(logits[1], head.codes[:, 1], reduction="none")
    assert torch.allclose(only_a.loss(head.obs, head.action, only_a.targets(head)), expected)
    assert not torch.allclose(full.loss(head.obs, head.action, full.targets(head)), expected)
    reward = {
        c: make_critic(RewardConfig(hidden=(8,), components=c), "boxclose", [], generator)
        for c in ("TA", "A", "T")
    }
    targets = {c: critic.targets(general)["reward"] for c, critic in reward.items()}
    sign = 2.0 * general.codes[:, 1].float() - 1.0
    assert torch.equal(targets["TA"], general.label_reward)
    assert torch.equal(targets["A"], sign)
    assert torch.allclose(targets["T"] + sign, general.label_reward)


def test_shuffled_labels_are_a_seeded_permutation_of_the_training_rows(tiny_data):
    expert, general = tiny_data
    runs = [
        critic_data(RewardConfig(shuffle_labels=True, split_seed=seed), expert, general)
        for seed in (0, 0, 1)
    ]
    first, again, other = runs
    assert sorted(first.labels) == sorted(general.labels)
    assert first.labels == again.labels and first.labels != other.labels
    # one permutation of its own stream moves text, codes and label reward together
    seed = stream_seed(0, SHUFFLE_STREAM)
    order = torch.randperm(len(general), generator=torch.Generator().manual_seed(seed))
    assert first.labels == [general.labels[i] for i in order.tolist()]
    assert torch.equal(first.codes, general.codes[order])
    assert torch.equal(first.label_reward, general.label_reward[order])
    assert (order == torch.arange(len(general))).float().mean() < 0.05  # rows not aligned
    assert torch.equal(first.obs, general.obs) and torch.equal(first.action, general.action)
    assert critic_data(RewardConfig(), expert, general) is general


def test_expert_only_critic_sees_only_expert_rows_and_holds_out_expert_episodes(tiny_data):
    expert, general = tiny_data
    overrides = {"critic.hidden": (8,), "critic.steps": 6, "critic.train_on": "expert"}
    overrides |= {"critic.holdout": 0.3, "critic.eval_every": 2, "hidden": (8,)}
    learner = make_learner("lc-bc-reward", task="boxclose", steps=2, **overrides)
    assert critic_of(learner.config).train_on == "expert"
    learner.fit(expert, general, steps=2, progress=False)
    assert learner.critic.history["evaluations"]
    fit = critic_fit(learner, expert, general)
    assert fit.data.is_expert.all() and fit.held is not None and fit.held.is_expert.all()
    assert len(fit.data) + len(fit.held) == len(expert)


def test_projector_regime_leaves_the_backbone_bitwise_and_none_changes_nothing(
    tiny_data, small_captioner
):
    expert, general = tiny_data
    normalizer = Normalizer.fit(general)
    for regime in ("projector", "none"):
        config = captioner(small_captioner, finetune=regime)
        generator = torch.Generator().manual_seed(0)
        critic = make_critic(config, "boxclose", general.labels, generator)
        before = {k: v.clone() for k, v in critic.state_dict().items()}
        losses = critic.fit(general, normalizer, generator, progress=False)
        after = critic.state_dict()
        backbone = [k for k in before if k.startswith("backbone.")]
        projector = [k for k in before if k.startswith("projector.")]
        assert all(torch.equal(before[k], after[k]) for k in backbone)
        changed = any(not torch.equal(before[k], after[k]) for k in projector)
        assert changed == (regime == "projector")
        assert len(losses) == (small_captioner["projector_steps"] if regime == "projector" else 0)
    overrides = {**learner_spec("lc-bc").tiny, "critic.finetune": "none"}
    none = make_learner("lc-bc", task="boxclose", steps=2, **overrides)
    none.fit(expert, general, steps=2, progress=False)
    assert not any(p.requires_grad for p in none.critic.parameters())


@pytest.mark.parametrize(
    "config, message",
    [
        (ClassifierConfig(components=""), "critic.components='': must be a non-empty subset"),
        (ClassifierConfig(components="AT"), "critic.components='AT': must be a non-empty"),
        (ClassifierConfig(components="TX"), "critic.components='TX'"),
        (RewardConfig(components="M"), "critic.components='M': the reward model's target"),
        (RewardConfig(train_on="both"), "critic.train_on='both': must be one of 'general'"),
        (CaptionerConfig(finetune="lora"), "critic.finetune='lora': must be one of 'full'"),
        (
            CaptionerConfig(finetune="projector", projector_epochs=0),
            "critic.finetune='projector': needs critic.projector_steps",
        ),
    ],
)
def test_bad_values_are_refused_in_one_line(config, message):
    with pytest.raises(ValueError) as error:
        config.check()
    assert message in str(error.value) and "\n" not in str(error.value)


def test_the_cli_refuses_a_bad_knob_with_exit_2(tiny_root, capsys):
    argv = ["--task", "boxclose", "--algo", "lc-bc-reward", "critic.components=AT"]
    with pytest.raises(SystemExit) as exit_info:
        train_main([*argv, "--root", str(tiny_root)])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "critic.components='AT'" in err
    assert len(err.strip().splitlines()) == 1


def test_every_knob_has_its_own_cache_file_and_defaults_keep_theirs(tiny_data, tmp_path):
    expert, general = tiny_data
    job = Job("boxclose", "lc-bc", 0, "cpu", str(tmp_path))
    normalizer = Normalizer.fit(general)
    default = CaptionerConfig()
    path = critic_path(job, default, general, normalizer)
    # the key of a default config is the one from before the fields existed
    legacy = dataclasses.asdict(default)
    for name in ("components", "shuffle_labels", "train_on", "finetune"):
        del legacy[name]
    assert cache_fields(default) == legacy
    knobs = [
        {"components": "A"},
        {"shuffle_labels": True},
        {"train_on": "expert"},
        {"finetune": "projector"},
        {"finetune": "none"},
    ]
    paths = {path}
    for knob in knobs:
        config = dataclasses.replace(default, **knob)
        paths.add(critic_path(job, config, general, normalizer, expert))
    assert len(paths) == 1 + len(knobs)
    fewer = expert.subset(expert.episode != expert.episode[0])
    expert_only = dataclasses.replace(default, train_on="expert")
    assert critic_path(job, expert_only, general, normalizer, fewer) not in paths


@pytest.mark.parametrize(
    "name, knob",
    [
        ("lc-bc", {"critic.components": "TM"}),
        ("lc-bc", {"critic.shuffle_labels": True}),
        ("lc-bc", {"critic.train_on": "expert"}),
        ("lc-bc", {"critic.finetune": "projector"}),
        ("lc-bc-classifier", {"critic.components": "A"}),
        ("lc-bc-reward", {"critic.components": "T", "critic.shuffle_labels": True}),
    ],
)
def test_lc_bc_with_each_knob_trains_end_to_end(tiny_data, name, knob):
    expert, general = tiny_data
    overrides = {**learner_spec(name).tiny, **knob}
    learner = make_learner(name, task="boxclose", device="cpu", log_every=1, **overrides)
    learner.fit(expert, general, steps=3, progress=False)
    assert learner.history and all(torch.isfinite(torch.tensor(r["loss"])) for r in learner.history)
