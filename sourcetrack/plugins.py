"""Plug-ins from outside the package: a user's method, vehicle or guidance policy in one file.

``SOURCETRACK_PLUGINS`` lists Python files or importable module names, separated by the path
separator (``:`` here). Each is imported once, before a registry is first consulted, so its
``@register`` decorators run; worker processes inherit the variable and load the same files.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from pathlib import Path

from sourcetrack.errors import InputError

ENV_VAR = "SOURCETRACK_PLUGINS"
_loaded: set[str] = set()


def load_plugins() -> None:
    for entry in os.environ.get(ENV_VAR, "").split(os.pathsep):
        entry = entry.strip()
        if not entry or entry in _loaded:
            continue
        _loaded.add(entry)
        try:
            if entry.endswith(".py"):
                _load_file(Path(entry))
            else:
                importlib.import_module(entry)
        except InputError:
            raise
        except Exception as exc:  # a plug-in's own error: name it and the plug-in
            _loaded.discard(entry)
            raise InputError(f"cannot load plug-in {entry!r}: {type(exc).__name__}: {exc}",
                             field=ENV_VAR) from None


def _load_file(path: Path) -> None:
    path = path.resolve()
    if not path.is_file():
        raise InputError(f"plug-in file {path} does not exist", field=ENV_VAR)
    name = "sourcetrack_plugin_" + hashlib.sha256(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # picklable by reference in worker processes
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
