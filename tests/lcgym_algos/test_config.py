"""Config resolution: each field's value and the layer that set it."""

import dataclasses
import math
import re

import pytest

from lcgym_algos import available_learners, format_config, learner_spec, make_config, resolve_config
from lcgym_algos.config import RUN_FIELDS, CritiqueConfig, critic_of, flatten
from lcgym_algos.fields import RULE, Bound, OneOf
from lcgym_algos.sampling import epochs_to_steps


def test_every_layer_is_named_and_later_layers_win():
    config, run, sources = resolve_config(
        "lc-bc-reward",
        "sweep",
        [("protocol", {"critic": {"epochs": 5}, "steps": 30}), ("command line", {"steps": 40})],
    )
    assert config.task == "sweep" and run.steps == 40 and config.critic.epochs == 5
    assert sources["steps"] == "command line" and sources["critic.epochs"] == "protocol"
    assert sources["lc_weight"] == "task file" and sources["seed"] == "default"
    assert set(sources) == set(flatten(config.to_dict())) | RUN_FIELDS
    _, _, lc_bc = resolve_config("lc-bc")
    assert lc_bc["grad_accum"] == "preset" and lc_bc["critic.kind"] == "default"
    assert make_config("lc-bc-reward", task="sweep", steps=40, **{"critic.epochs": 5}) == config


def test_format_config_prints_one_line_per_field():
    config, run, sources = resolve_config("bc", layers=[("command line", {"steps": 7})])
    lines = format_config(config, run, sources).splitlines()
    assert "steps = 7  # command line" in lines and "lr = 0.01  # task file" in lines
    assert len(lines) == len(flatten(config.to_dict())) + len(RUN_FIELDS)


def test_unknown_fields_are_refused():
    with pytest.raises(ValueError, match="has no field 'hiden'"):
        resolve_config("bc", layers=[("command line", {"hiden": (3,)})])


def test_one_rounding_rule_keeps_the_cpu_protocol_critic_lengths():
    # captioner, 1 epoch at batch 128 over D_G (BoxClose 76,132, Sweep 73,671): as with round()
    assert [epochs_to_steps(1, n, 128) for n in (76_132, 73_671)] == [595, 576]
    assert epochs_to_steps(5, 76_132, 256) == 1487 and epochs_to_steps(0.001, 10, 128) == 1


def test_every_registered_task_configures_every_learner_from_its_task_file():
    from lcgym import list_tasks
    from lcgym_algos import available_learners

    for task in list_tasks():
        for name in available_learners():
            _, _, sources = resolve_config(name, task.name)  # unknown fields would raise
            assert "task file" in sources.values(), f"{task.name}.toml sets nothing for {name}"


def _critique_free() -> list[str]:
    return [n for n in available_learners() if critic_of(learner_spec(n).make_config()) is None]


def test_learners_without_a_critique_refuse_its_settings_naming_those_that_take_them():
    lc = [n for n in available_learners() if n not in _critique_free()]
    assert {"bc", "dp", "cql", "dt", "dwbc", "edp"} <= set(_critique_free()) and "lc-bc" in lc
    for name in [*_critique_free(), "d3rlpy:IQLConfig"]:
        for field in dataclasses.fields(CritiqueConfig):
            with pytest.raises(ValueError) as err:
                make_config(name, **{field.name: None if field.name == "critic" else 1})
            message = str(err.value)
            assert f"{name} has no field {field.name!r} (a field of " in message
            assert all(n in message for n in lc) and "\n" not in message


def test_run_settings_are_the_runs_not_the_learner_configs():
    _, run, sources = resolve_config("td3+bc", layers=[("cli", {"steps": 9, "epochs": 2})])
    assert (run.steps, run.epochs, sources["steps"]) == (9, 2, "cli")
    for name in available_learners():
        assert not {f.name for f in dataclasses.fields(make_config(name))} & RUN_FIELDS
    with pytest.raises(ValueError, match="log_every=0: must be positive"):
        make_config("bc", log_every=0)
    with pytest.raises(ValueError, match="steps=-1: must not be negative"):
        make_config("bc", steps=-1)


def _outside(rule: object, value: object) -> object:
    """A value that breaks ``rule`` (a declared Bound or OneOf)."""
    if isinstance(rule, OneOf):
        return "nosuch"
    assert isinstance(rule, Bound)
    if rule.high < math.inf:
        return rule.high + (1 if rule.high_closed else 0)
    return type(value)(rule.low) if rule.low_open else type(value)(rule.low - 1)


def test_every_declared_rule_is_enforced_on_its_field():
    checked = set()
    for name in available_learners():
        config = learner_spec(name).make_config()
        critic = critic_of(config)
        nested = [("", config)] + ([("critic.", critic)] if critic is not None else [])
        for prefix, owner in nested:
            for field in dataclasses.fields(owner):
                rule = field.metadata.get(RULE)
                if not isinstance(rule, Bound | OneOf):
                    continue
                value = _outside(rule, getattr(owner, field.name))
                path = prefix + field.name
                with pytest.raises(ValueError, match=f"^{path}="):
                    make_config(name, **{path: value})
                checked.add(path)
    assert {"lr", "batch_size", "critic.holdout", "ema_max_decay", "sampler"} <= checked


@pytest.mark.parametrize(
    ("name", "overrides", "message"),
    [
        (
            "dp",
            {"dims": (8, 16, 32), "pred_horizon": 2},
            "pred_horizon=2: must be divisible by 2^2",
        ),
        ("lc-bc-reward", {"critic.eval_every": 5}, "critic.eval_every=5: needs critic.holdout > 0"),
        ("lc-bc-reward", {"critic.patience": 2}, "critic.patience=2: needs critic.eval_every > 0"),
        ("lc-bc", {"critic": None}, "critic=None: an LC learner needs a critic config"),
        ("lpb-offline", {"refine_optimizer": "lbfgs"}, "refine_optimizer='lbfgs': must be one of"),
    ],
)
def test_cross_field_rules_are_the_configs_own(name, overrides, message):
    with pytest.raises(ValueError, match="^" + re.escape(message)):
        make_config(name, **overrides)
