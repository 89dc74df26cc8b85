"""The optional dependencies: every extra's packages are in ``all`` (``pip install
'sourcetrack[all]'`` installs every optional one); ``dev`` is the tools, not a feature."""

from __future__ import annotations

import tomllib
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def test_all_extra_has_every_optional_dependency() -> None:
    extras = tomllib.loads(PYPROJECT.read_text())["project"]["optional-dependencies"]
    everything = set(extras["all"])
    for name, deps in extras.items():
        if name in ("all", "dev"):
            continue
        missing = set(deps) - everything
        assert not missing, f"extra {name!r}: {sorted(missing)} not in the 'all' extra"
    core = tomllib.loads(PYPROJECT.read_text())["project"]["dependencies"]
    assert not everything & set(core)
