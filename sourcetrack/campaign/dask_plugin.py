"""The dask worker plugin that installs plumes in worker processes (the dask backend only).

Kept apart from ``worker`` so that loky workers and study processes never import
``distributed`` (over a second per process).
"""

from __future__ import annotations

from typing import Any

from distributed.diagnostics.plugin import WorkerPlugin

from sourcetrack.campaign.worker import INSTALLED


class PlumeInstaller(WorkerPlugin):
    """Hands one plume to every worker process, current and future (``InstalledPlume``)."""

    def __init__(self, cache_key: str, plume: Any):
        self.cache_key = cache_key
        self.plume = plume
        self.name = f"sourcetrack-plume-{cache_key}"

    def setup(self, worker: Any) -> None:
        INSTALLED[self.cache_key] = self.plume

    def teardown(self, worker: Any) -> None:
        INSTALLED.pop(self.cache_key, None)
