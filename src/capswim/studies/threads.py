"""The thread count of a local cluster's workers: Numba made to agree with the environment.

A local worker process is given ``NUMBA_NUM_THREADS`` (and the BLAS and
OpenMP counts) in its environment as it is spawned
(:func:`capswim.studies.cluster.thread_environment`), and each task bounds
its own thread with ``numba.set_num_threads``. Between the two, Numba may
hold a stale count: :class:`NumbaThreads`, registered on the cluster before
any task runs, makes it read the environment again. Imported only when a
local cluster is opened (it imports ``distributed``).
"""

from __future__ import annotations

import os

from distributed import WorkerPlugin

__all__ = ["configure_numba_threads", "NumbaThreads"]


def configure_numba_threads() -> None:
    """Make this worker process's Numba configuration say what its environment says (once,
    as the pool is configured: :class:`NumbaThreads`, before any task runs).

    Numba reads ``NUMBA_NUM_THREADS`` (the size of its thread pool, fixed once
    the pool is launched) when it is imported, and again before every
    compilation, which raises RuntimeError if the value differs from the size
    of a launched pool. A spawned Dask worker re-imports the parent's
    ``__main__`` (the ``capswim`` script imports capswim.cli, hence numba)
    before its Nanny sets ``env``: numba's configuration still holds the
    parent's value (by default the number of cores). So it is re-read here,
    before a task launches the pool; a pool launched earlier keeps its size,
    and the environment is made to say that size (the one write of
    ``os.environ`` here, made while the pool is configured, never by a task).
    """
    import numba

    try:
        numba.config.reload_config()
    except RuntimeError:                # a pool of another size runs already: it keeps
        os.environ["NUMBA_NUM_THREADS"] = str(numba.config.NUMBA_NUM_THREADS)  # its size,
        numba.config.reload_config()    # and later compilations read that size


class NumbaThreads(WorkerPlugin):
    """Dask worker plugin: each worker of a local cluster reads its Numba configuration again
    at start-up (:func:`configure_numba_threads`), before any task runs."""

    name = "capswim-numba-threads"

    def setup(self, worker):
        configure_numba_threads()
