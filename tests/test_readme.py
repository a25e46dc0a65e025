"""The README's Python example and commands stay true."""

import math
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_readme_example_runs():
    blocks = re.findall(r"```python\n(.*?)```", README, flags=re.S)
    assert blocks, "the README has a Python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["learner"].num_observed == 20
    measures = namespace["measures"]
    assert list(measures) == ["p_truth", "close_mass", "map_alignment", "regret"]
    assert all(type(value) is float for value in measures.values())
    assert math.isfinite(measures["regret"])


def test_ci_runs_the_readme_test_command():
    commands = re.findall(r"```bash\n(.*?)```", README, flags=re.S)[0]
    test_command = [line for line in commands.splitlines() if "pytest" in line]
    assert len(test_command) == 1
    assert test_command[0] in (ROOT / ".ci" / "run").read_text()
