"""The tuned Stokeslet kernel against its direct twin, and the Stokeslet itself."""

import numpy as np
import pytest

from capswim import icosphere
from capswim.kernels import stokeslet_sum, stokeslet_sum_direct


def test_fast_kernel_equals_direct_twin_to_rounding():
    rng = np.random.default_rng(0)
    src = rng.normal(size=(700, 3))
    F = rng.normal(size=(700, 3))
    tgt = rng.normal(size=(333, 3)) * 2.0
    a = stokeslet_sum(src, F, tgt, mu=1.7)
    b = stokeslet_sum_direct(src, F, tgt, mu=1.7)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())


def test_self_pairs_are_skipped_on_the_sources():
    m = icosphere(3)
    F = np.random.default_rng(1).normal(size=m.nodes.shape)
    a = stokeslet_sum(m.nodes, F)
    b = stokeslet_sum_direct(m.nodes, F)
    assert np.all(np.isfinite(a))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-13 * np.abs(b).max())


def test_single_stokeslet_analytic():
    # u = (F/r + (F.r) r / r^3) / (8 pi mu)
    F = np.array([[0.3, -1.0, 2.0]])
    x = np.array([[1.0, 2.0, -0.5]])
    r = np.linalg.norm(x)
    exact = (F / r + (F @ x.T) * x / r**3) / (8 * np.pi * 2.0)
    np.testing.assert_allclose(stokeslet_sum(np.zeros((1, 3)), F, x, mu=2.0), exact, rtol=1e-14)


@pytest.mark.parametrize("kw,match", [
    (dict(sources=np.zeros((3, 2)), forces=np.zeros((3, 2))), "sources"),
    (dict(sources=np.zeros((3, 3)), forces=np.zeros((2, 3))), "forces"),
    (dict(sources=np.zeros((3, 3)), forces=np.full((3, 3), np.nan)), "forces"),
    (dict(sources=np.zeros((3, 3)), forces=np.zeros((3, 3)), mu=-1.0), "mu"),
    (dict(sources=np.zeros((3, 3)), forces=np.zeros((3, 3)), targets=np.zeros(3)), "targets"),
])
def test_bad_input(kw, match):
    with pytest.raises(ValueError, match=match):
        stokeslet_sum(**kw)
    with pytest.raises(ValueError, match=match):
        stokeslet_sum_direct(**kw)
