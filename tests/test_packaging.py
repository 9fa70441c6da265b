"""The project installs whole: every subpackage of optcover is in pyproject's package list (a
non-editable ``pip install .`` ships only the packages listed)."""

from pathlib import Path

import tomllib

ROOT = Path(__file__).resolve().parents[1]


def test_every_subpackage_is_listed_in_pyproject():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for init in (ROOT / "optcover").rglob("__init__.py")
    }
    assert found <= listed, f"not in pyproject's packages: {sorted(found - listed)}"
    # the data package is mapped from data/
    assert (
        ROOT / config["tool"]["setuptools"]["package-dir"]["optcover.data"] / "__init__.py"
    ).exists()
