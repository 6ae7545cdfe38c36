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


# --------------------------------------------------------------------------- mixed precision

def _term_scale(src, F, tgt):
    """``sum_j |J(x_k - y_j) F_j| / (8 pi)`` per target: the scale of float32 rounding."""
    d = tgt[:, None, :] - src[None]
    r = np.linalg.norm(d, axis=2)
    with np.errstate(divide="ignore"):
        rinv = np.where(r > 0, 1.0 / r, 0.0)
    terms = F[None] * rinv[..., None] + (np.einsum("knd,nd->kn", d, F) * rinv**3)[..., None] * d
    return np.linalg.norm(terms, axis=2).sum(axis=1) / (8 * np.pi)


@pytest.mark.parametrize("direct", [False, True], ids=["fast", "twin"])
def test_mixed_precision_error_is_float32_rounding_relative_to_the_sum(direct):
    # sources far from the origin: without re-centring, rounding the
    # coordinates to float32 would cost 100 times more
    rng = np.random.default_rng(3)
    src = rng.normal(size=(1000, 3)) * 3 + [100.0, -100.0, 100.0]
    F = rng.normal(size=(1000, 3))
    tgt = np.vstack([src[:200], src[200:400] + rng.normal(size=(200, 3))])
    fn = stokeslet_sum_direct if direct else stokeslet_sum
    u = fn(src, F, tgt, mu=1.3, precision="mixed")
    u64 = stokeslet_sum_direct(src, F, tgt, mu=1.3)
    err = np.linalg.norm(u - u64, axis=1) / (_term_scale(src, F, tgt) / 1.3)
    # a few float32 ulps (eps32 = 6e-8) at worst, and really float32 (not float64)
    assert err.max() < 1e-6, err.max()
    assert np.median(err) > 1e-10, np.median(err)


@pytest.mark.parametrize("n", [1, 255, 256, 257, 700])
def test_mixed_fast_kernel_equals_its_twin_across_block_edges(n):
    rng = np.random.default_rng(n)
    src = rng.normal(size=(n, 3))
    F = rng.normal(size=(n, 3))
    tgt = np.vstack([src, rng.normal(size=(50, 3)) * 2.0])       # self pairs skipped
    a = stokeslet_sum(src, F, tgt, precision="mixed")
    b = stokeslet_sum_direct(src, F, tgt, precision="mixed")
    assert np.all(np.isfinite(a))
    scale = _term_scale(src, F, tgt)[:, None]
    excess = np.abs(a - b) - 1e-6 * scale
    assert excess.max() <= 0.0, excess.max()
    np.testing.assert_allclose(a, stokeslet_sum(src, F, tgt), rtol=0, atol=1e-6 * scale.max())


def test_bad_precision_is_named():
    with pytest.raises(ValueError, match="precision must be one of 'float64', 'mixed'"):
        stokeslet_sum(np.zeros((3, 3)), np.zeros((3, 3)), precision="float32")
    with pytest.raises(ValueError, match="precision"):
        stokeslet_sum_direct(np.zeros((3, 3)), np.zeros((3, 3)), precision="half")
