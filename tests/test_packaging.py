"""The torch pin: pyproject, the Makefile's CPU wheel and the records agree."""

import json
import re
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_torch_is_pinned_to_the_makefiles_wheel_and_the_records_version():
    makefile = re.findall(r"pip install --quiet torch==([\d.]+)", (ROOT / "Makefile").read_text())
    assert len(makefile) == 1
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    pins = [d for d in project["dependencies"] if re.match(r"torch\b", d)]
    assert pins == [f"torch=={makefile[0]}"]
    records = (ROOT / "docs/results/bench/records/cpu-v2").glob("*/*/seed*.json")
    versions = {json.loads(path.read_text())["versions"]["torch"] for path in records}
    assert versions == {f"{makefile[0]}+cpu"}
