"""The import directions the README's Architecture section states, checked on the source.

Every import counts, including those inside functions (the registries' lazy imports in config
are the one documented exception: validation consults the plug-in registries).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "sourcetrack"

#: package or module -> prefixes it must never import
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "trackers": ("sourcetrack.sim", "sourcetrack.session", "sourcetrack.campaign",
                 "sourcetrack.report", "sourcetrack.trial", "sourcetrack.cli",
                 "sourcetrack.triallog", "h5py"),
    "session": ("sourcetrack.sim", "sourcetrack.campaign", "sourcetrack.report",
                "sourcetrack.trial", "sourcetrack.cli", "sourcetrack.triallog", "h5py"),
    "sim": ("sourcetrack.trackers", "sourcetrack.session", "sourcetrack.campaign",
            "sourcetrack.report", "sourcetrack.trial", "sourcetrack.cli"),
    # land and currents: below the simulator and the session, which both use them
    "site": ("sourcetrack.sim", "sourcetrack.trackers", "sourcetrack.session",
             "sourcetrack.campaign", "sourcetrack.report", "sourcetrack.trial",
             "sourcetrack.cli"),
    "report": ("sourcetrack.sim", "sourcetrack.trackers", "sourcetrack.session",
               "sourcetrack.campaign", "sourcetrack.trial"),
    # the campaign runs a TrialRunner: it knows neither the simulator nor the trial; it may use
    # the trackers' public face (registry, labels), not their modules
    "campaign": ("sourcetrack.trackers.", "sourcetrack.session", "sourcetrack.report",
                 "sourcetrack.sim", "sourcetrack.trial", "numba"),
}
#: the ground floor: these import nothing of ours but errors and atomic writes (the
#: registries: plug-ins)
GROUND = ("observation.py", "grid.py", "errors.py", "atomic.py", "hashing.py", "plugins.py",
          "outcome.py", "registry.py", "manifest.py", "sweep_manifest.py", "interrupts.py",
          "jsonfile.py")
#: what the ground floor may import of ours
GROUND_ALLOWED = ("sourcetrack.errors", "sourcetrack.plugins", "sourcetrack.atomic",
                  "sourcetrack.jsonfile")


def _imports(path: Path) -> list[str]:
    names = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.append(node.module)
    return names


@pytest.mark.parametrize("place", sorted(FORBIDDEN))
def test_layers_import_downwards_only(place):
    bad = []
    for path in sorted((PKG / place).rglob("*.py")):
        for name in _imports(path):
            if name.startswith(FORBIDDEN[place]):
                bad.append(f"{path.relative_to(PKG.parent)} imports {name}")
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("module", GROUND)
def test_ground_floor_imports_only_errors_and_plugins(module):
    names = [n for n in _imports(PKG / module)
             if n.startswith("sourcetrack") and n not in GROUND_ALLOWED]
    assert not names, f"{module} imports {names}"
