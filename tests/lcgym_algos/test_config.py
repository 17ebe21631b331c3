"""Config resolution: each field's value and the layer that set it."""

import pytest

from lcgym_algos import format_config, make_config, resolve_config
from lcgym_algos.config import flatten
from lcgym_algos.sampling import epochs_to_steps


def test_every_layer_is_named_and_later_layers_win():
    config, sources = resolve_config(
        "lc-bc-reward",
        "sweep",
        [("protocol", {"critic": {"epochs": 5}, "steps": 30}), ("command line", {"steps": 40})],
    )
    assert config.task == "sweep" and config.steps == 40 and config.critic.epochs == 5
    assert sources["steps"] == "command line" and sources["critic.epochs"] == "protocol"
    assert sources["lc_weight"] == "task file" and sources["seed"] == "default"
    assert set(sources) == set(flatten(config.to_dict()))
    _, lc_bc = resolve_config("lc-bc")
    assert lc_bc["grad_accum"] == "preset" and lc_bc["critic.kind"] == "default"
    assert make_config("lc-bc-reward", task="sweep", steps=40, **{"critic.epochs": 5}) == config


def test_format_config_prints_one_line_per_field():
    config, sources = resolve_config("bc", layers=[("command line", {"steps": 7})])
    lines = format_config(config, sources).splitlines()
    assert "steps = 7  # command line" in lines and "lr = 0.01  # task file" in lines
    assert len(lines) == len(flatten(config.to_dict()))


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
            _, sources = resolve_config(name, task.name)  # unknown fields would raise
            assert "task file" in sources.values(), f"{task.name}.toml sets nothing for {name}"
