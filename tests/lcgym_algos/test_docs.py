"""The "Adding a learner" example of docs/algorithms.md runs as written."""

import re
from pathlib import Path

import lcgym_algos.registry as registry

DOC = Path(__file__).resolve().parents[2] / "docs" / "algorithms.md"


def test_adding_a_learner_example_registers_fits_and_predicts(tiny_data, monkeypatch):
    section = DOC.read_text().split("## Adding a learner", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.DOTALL).group(1)
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._REGISTRY))
    expert, general = tiny_data
    namespace = {"expert": expert, "general": general}
    exec(compile(code, str(DOC), "exec"), namespace)
    learner = namespace["learner"]
    assert learner.step == 20 and "linear-bc" in registry.available_learners()
    assert namespace["actions"].shape == (3, 4)
