"""One GPU per Dask worker (capswim.studies.gpus), without a GPU: the placement alone."""

from __future__ import annotations

import os

import pytest

from capswim.studies.gpus import OneGpuPerWorker, gpu_for_worker, visible_gpus


def test_visible_gpus_follow_cuda_visible_devices(monkeypatch):
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "2, 5,GPU-ab12")
    assert visible_gpus() == ["2", "5", "GPU-ab12"]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert visible_gpus() == []
    monkeypatch.delenv("CUDA_VISIBLE_DEVICES")
    monkeypatch.setenv("NUMBA_ENABLE_CUDASIM", "1")
    assert visible_gpus() == []                     # the simulator's device is no card to share


def test_gpu_for_worker_round_robin():
    gpus = ["0", "1", "2"]
    assert [gpu_for_worker(i, gpus) for i in range(5)] == ["0", "1", "2", "0", "1"]
    assert gpu_for_worker("4", gpus) == "1"
    assert gpu_for_worker("tcp://10.0.0.1:4567", gpus) is None   # an external worker: left alone
    assert gpu_for_worker(0, []) is None


def _seen():
    return os.environ.get("CUDA_VISIBLE_DEVICES")


def test_only_cuda_studies_get_gpus(monkeypatch):
    from types import SimpleNamespace

    from capswim.studies.cluster import cuda_gpus

    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "0,1")
    cpu, gpu = (SimpleNamespace(numerics=SimpleNamespace(backend=b)) for b in ("cpu", "cuda"))
    assert cuda_gpus([cpu, cpu]) is None
    assert cuda_gpus([cpu, gpu]) == ["0", "1"]
    monkeypatch.setenv("CUDA_VISIBLE_DEVICES", "")
    assert cuda_gpus([gpu]) is None                 # no GPU to share: the plain local cluster


@pytest.mark.timeout(240)
def test_local_workers_each_see_their_own_gpu():
    from capswim.studies.cluster import open_client

    with open_client(gpus=["3", "7"]) as client:     # workers default to one per GPU
        seen = client.run(_seen)                      # {worker address: value}
    assert sorted(seen.values()) == ["3", "7"]
