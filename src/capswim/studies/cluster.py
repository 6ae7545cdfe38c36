"""The cluster connection: a Dask client on a local cluster or an external scheduler.

:func:`open_client` opens a ``LocalCluster`` of worker processes (one Dask
thread each, ``threads`` compute threads per process, set in each worker's
environment as it is spawned by :func:`thread_environment`, and in Numba as
the pool is configured: :class:`capswim.studies.threads.NumbaThreads`; on a
machine with several GPUs one GPU per worker:
:class:`capswim.studies.gpus.OneGpuPerWorker`) or connects to an external
scheduler (:func:`capswim.studies.scheduler.connect`). Nothing here starts a
run: that is the pool's (:mod:`capswim.studies.pool`).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import warnings

from .scheduler import connect
from .shutdown import quiet_local_cluster

__all__ = ["thread_environment", "cuda_gpus", "open_client", "n_workers"]

_THREAD_VARIABLES = ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                     "MKL_NUM_THREADS")


def thread_environment(threads: int) -> dict[str, str]:
    """Environment that limits a worker process to ``threads`` threads."""
    return {v: str(threads) for v in _THREAD_VARIABLES}


def cuda_gpus(configs) -> list[str] | None:
    """The GPUs to share out among local workers when any of ``configs`` uses the CUDA backend.

    ``None`` when none does (or no GPU is visible): then the local cluster is
    the CPU one (:mod:`capswim.studies.gpus`, docs/cluster.md).
    """
    if not any(c.numerics.backend == "cuda" for c in configs):
        return None
    from .gpus import visible_gpus

    return visible_gpus() or None


@contextlib.contextmanager
def _sigint_ignored():
    """While open, SIGINT is ignored in this process, and so in the worker processes spawned
    meanwhile, which keep that for good (Python leaves an ignored SIGINT alone). A terminal's
    Ctrl-C goes to the whole process group: so it reaches only capswim, whose pool asks the
    runs to stop at a checkpoint of their own before the cluster closes
    (:meth:`capswim.studies.pool.RunPool.__exit__`), instead of killing the workers under
    them. Nothing is changed outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def open_client(scheduler: str | None = None, *, workers: int | None = None,
                threads: int = 1, gpus=None, timeout: float = 10.0):
    """A ``dask.distributed.Client``: on ``scheduler`` (an address such as
    ``tcp://host:8786``, or a scheduler JSON file; :func:`connect`, waiting at
    most ``timeout`` seconds) if given, else on a ``LocalCluster`` of
    ``workers`` processes (default cpu_count // threads) with one Dask thread
    each and ``threads`` compute threads per process.
    ``gpus`` (``CUDA_VISIBLE_DEVICES`` entries, local clusters only): worker
    ``i`` sees only ``gpus[i % len(gpus)]``, and ``workers`` defaults to
    ``len(gpus)`` (:class:`capswim.studies.gpus.OneGpuPerWorker`).
    Closed (and the local cluster shut down) on exit.
    """
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = connect(scheduler, timeout=timeout)
        try:
            yield client
        finally:
            client.close()
        return
    if workers is None:
        workers = len(gpus) if gpus else max(1, (os.cpu_count() or 1) // threads)
    # One task per worker at a time (the default 1.1 lets a worker hold two),
    # so that a worker that dies takes no other case down with it. Without a
    # dashboard the scheduler still serves /health on 8787, or on a free port
    # with a warning when another cluster holds 8787: that warning is noise.
    with warnings.catch_warnings(), _sigint_ignored(), \
            dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        warnings.filterwarnings("ignore", message=r"Port \d+ is already in use")
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None, env=thread_environment(threads))
    with quiet_local_cluster(), cluster, Client(cluster) as client:
        from .threads import NumbaThreads

        client.register_plugin(NumbaThreads())
        if gpus:
            from .gpus import OneGpuPerWorker

            client.register_plugin(OneGpuPerWorker(gpus))
        yield client


def n_workers(client) -> int:
    """Number of workers (each one runs one case at a time) the client sees."""
    return max(1, len(client.nthreads()))
