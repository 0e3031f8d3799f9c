"""The Dask worker plugin of sweeps (imports distributed, so it lives apart from the worker)."""

from __future__ import annotations

from distributed.diagnostics.plugin import WorkerPlugin

from .worker import close_pools


class SlavePoolPlugin(WorkerPlugin):
    """Frees the worker's pooled FMU instances (and their extraction folders) when it closes."""

    name = "l1fmu-slave-pool"

    def teardown(self, worker) -> None:
        close_pools()
