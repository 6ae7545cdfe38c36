"""One GPU per Dask worker: the sweep runner's device placement (docs/cluster.md).

A case with ``numerics.backend = "cuda"`` runs on ``numerics.device``
(default 0) of the devices its worker process sees. On a machine with several
GPUs, each worker process is made to see exactly one of them by setting
``CUDA_VISIBLE_DEVICES`` in it before CUDA starts there, so every case keeps
``numerics.device = 0`` (its config, and so its resume, do not depend on the
worker it lands on) and no two workers share a card.

:class:`OneGpuPerWorker` is a Dask worker plugin that does this by the
worker's position in a local cluster (worker names 0, 1, ... as
``LocalCluster`` gives them); :func:`visible_gpus` lists the GPUs to share
out. On an external cluster, start one worker per GPU with the GPU already
chosen (``CUDA_VISIBLE_DEVICES=i dask worker ...``, SLURM's
``--gpus-per-task=1``, or ``dask cuda worker`` from the dask-cuda package):
see docs/cluster.md.
"""

from __future__ import annotations

import os

from distributed import WorkerPlugin

__all__ = ["visible_gpus", "OneGpuPerWorker", "gpu_for_worker"]

_ENV = "CUDA_VISIBLE_DEVICES"


def visible_gpus() -> list[str]:
    """The GPUs this process may hand out, as ``CUDA_VISIBLE_DEVICES`` entries.

    The entries of ``CUDA_VISIBLE_DEVICES`` when it is set (an empty value:
    none), else ``"0" ... "n-1"`` for the ``n`` devices the CUDA driver
    reports; ``[]`` without numba-cuda, without a driver, or under the CUDA
    simulator (whose one device is no card to share).
    """
    if _ENV in os.environ:
        return [g.strip() for g in os.environ[_ENV].split(",") if g.strip()]
    if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0"):
        return []
    try:
        import numba_cuda  # noqa: F401
        from numba import cuda

        if not cuda.is_available():
            return []
        return [str(i) for i in range(len(cuda.gpus))]
    except Exception:  # noqa: BLE001 - no usable CUDA: nothing to share out
        return []


def gpu_for_worker(name, gpus: list[str]) -> str | None:
    """The GPU of the worker called ``name``: ``gpus[name % len(gpus)]`` for an integer name."""
    if not gpus:
        return None
    try:
        index = int(name)
    except (TypeError, ValueError):
        return None
    return gpus[index % len(gpus)]


class OneGpuPerWorker(WorkerPlugin):
    """Dask worker plugin: worker ``i`` of a local cluster sees only ``gpus[i % len(gpus)]``.

    Register it before any task runs (CUDA reads ``CUDA_VISIBLE_DEVICES``
    once, when a process first initialises it):
    ``client.register_plugin(OneGpuPerWorker(visible_gpus()))``. A worker
    whose name is not an integer (an external cluster's) is left alone.
    """

    name = "capswim-one-gpu-per-worker"

    def __init__(self, gpus):
        self.gpus = [str(g) for g in gpus]

    def setup(self, worker):
        gpu = gpu_for_worker(worker.name, self.gpus)
        if gpu is not None:
            os.environ[_ENV] = gpu
