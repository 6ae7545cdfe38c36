"""Free-space Stokeslet sums on the CPU (Numba, all cores) and their direct twin.

The velocity that point forces ``F_j`` (exerted on the fluid, force units) at
``y_j`` induce at ``x_k`` (docs/model.md section 4):

    u(x_k) = 1/(8 pi mu) sum_j J(x_k - y_j) F_j,   J(r) = I/|r| + r r^T/|r|^3

Pairs at zero distance (a target on its own source) are skipped: the self
term of the single layer is the singular quadrature's job.

The fast kernel works on a structure-of-arrays copy, one target per
iteration of a parallel loop and a branch-free inner loop over the sources
that LLVM vectorises (``fastmath`` with reassociation, but without the
no-NaN/no-Inf flags, so the zero-distance select stays exact).

``precision="mixed"`` evaluates the pair terms in float32 on coordinates
re-centred on the sources' centre (so that rounding the positions costs
``eps32 |x - c|``, not ``eps32 |x|``), sums them in float32 over blocks of
:data:`MIXED_BLOCK` sources per target and accumulates the block sums in
float64: the error stays at float32 rounding relative to ``sum_j |J F_j|``
(it does not grow with N). LLVM turns ``1/sqrt`` into the hardware
reciprocal square root and one Newton step in float32, so the sum avoids
the divider that bounds the float64 kernel, and twice as many lanes fit a
vector register.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["stokeslet_sum", "stokeslet_sum_direct", "dual_kernel", "PARALLEL_MIN_PAIRS",
           "PRECISIONS", "MIXED_BLOCK"]

#: The precisions of the far-field sums (``numerics.precision``).
PRECISIONS = ("float64", "mixed")

#: Sources per float32 partial sum of the mixed-precision kernel (a fixed trip
#: count, so that the inner loop vectorises without a remainder; the sources
#: are padded with zero forces to a multiple of it).
MIXED_BLOCK = 256

_FASTMATH = {"reassoc", "contract", "arcp", "nsz"}

#: Pair interactions (a call's size) below which a kernel runs on one thread: waking
#: the thread pool costs tens of microseconds on an idle machine and whole
#: scheduler time slices on a busy one, more than a small sum itself.
PARALLEL_MIN_PAIRS = 2_000_000


class dual_kernel:
    """A Numba kernel compiled twice, on one thread and on all cores: the one
    serial/parallel dispatcher of every kernel that has both builds.

    Declared as ``@dual_kernel(pairs=estimate, **numba_options)`` on the
    kernel's Python source, where ``estimate(*args)`` is the size of a call
    in pair-interaction equivalents (one Stokeslet pair, about 20 flops).
    ``kernel(*args)`` runs the parallel build when that size is at least
    :data:`PARALLEL_MIN_PAIRS`, else the serial one; both compute the same
    thing (``prange`` is ``range`` in the serial build).
    ``kernel.build_for(*args)`` is the build a call would run;
    ``kernel.serial`` and ``kernel.parallel`` are the builds themselves, with
    distinct names so that Numba's on-disk cache keeps them apart.
    """

    def __init__(self, *, pairs, **options):
        self.pairs = pairs
        self.options = options
        self.serial = self.parallel = None

    def __call__(self, *args):
        if self.serial is None:                      # decorating the kernel's source
            (fn,) = args
            self._build(fn)
            return self
        return self.build_for(*args)(*args)

    def build_for(self, *args):
        """The build that a call with ``args`` runs (by its size in pairs)."""
        return self.parallel if self.pairs(*args) >= PARALLEL_MIN_PAIRS else self.serial

    def _build(self, fn):
        import types

        def clone(suffix):
            g = types.FunctionType(fn.__code__, fn.__globals__, fn.__name__ + suffix,
                                   fn.__defaults__, fn.__closure__)
            g.__qualname__ = fn.__qualname__ + suffix
            g.__doc__ = fn.__doc__
            return g

        self.serial = numba.njit(parallel=False, **self.options)(clone("_serial"))
        self.parallel = numba.njit(parallel=True, **self.options)(clone("_parallel"))
        self.__doc__ = fn.__doc__


@dual_kernel(pairs=lambda sx, sy, sz, fx, fy, fz, tx, *_: sx.shape[0] * tx.shape[0],
             fastmath=_FASTMATH, cache=True, boundscheck=False)
def _stokeslet_soa(sx, sy, sz, fx, fy, fz, tx, ty, tz, ux, uy, uz):
    n = sx.shape[0]
    for k in numba.prange(tx.shape[0]):
        xk = tx[k]
        yk = ty[k]
        zk = tz[k]
        ax = 0.0
        ay = 0.0
        az = 0.0
        for j in range(n):
            dx = xk - sx[j]
            dy = yk - sy[j]
            dz = zk - sz[j]
            r2 = dx * dx + dy * dy + dz * dz
            nz = r2 > 0.0
            rinv = 1.0 / np.sqrt(r2 if nz else 1.0)
            rinv = rinv if nz else 0.0
            fr = (dx * fx[j] + dy * fy[j] + dz * fz[j]) * rinv * rinv
            ax += (fx[j] + fr * dx) * rinv
            ay += (fy[j] + fr * dy) * rinv
            az += (fz[j] + fr * dz) * rinv
        ux[k] = ax
        uy[k] = ay
        uz[k] = az


@dual_kernel(pairs=lambda sx, sy, sz, fx, fy, fz, tx, *_: sx.shape[0] * tx.shape[0],
             fastmath=_FASTMATH, cache=True, boundscheck=False)
def _stokeslet_soa_mixed(sx, sy, sz, fx, fy, fz, tx, ty, tz, ux, uy, uz):
    """float32 pair terms, float32 sums over blocks of MIXED_BLOCK sources,
    float64 accumulation of the blocks (sources padded to whole blocks)."""
    nb = sx.shape[0] // MIXED_BLOCK
    one = np.float32(1.0)
    zero = np.float32(0.0)
    for k in numba.prange(tx.shape[0]):
        xk = tx[k]
        yk = ty[k]
        zk = tz[k]
        bx = 0.0
        by = 0.0
        bz = 0.0
        for jb in range(nb):
            ax = zero
            ay = zero
            az = zero
            j0 = jb * MIXED_BLOCK
            for jj in range(MIXED_BLOCK):
                j = j0 + jj
                dx = xk - sx[j]
                dy = yk - sy[j]
                dz = zk - sz[j]
                r2 = dx * dx + dy * dy + dz * dz
                nz = r2 > zero
                rinv = one / np.sqrt(r2 if nz else one)
                rinv = rinv if nz else zero
                fr = (dx * fx[j] + dy * fy[j] + dz * fz[j]) * rinv * rinv
                ax += (fx[j] + fr * dx) * rinv
                ay += (fy[j] + fr * dy) * rinv
                az += (fz[j] + fr * dz) * rinv
            bx += ax
            by += ay
            bz += az
        ux[k] = bx
        uy[k] = by
        uz[k] = bz


def _mixed_inputs(sources, forces, targets):
    """Structure-of-arrays float32 copies, re-centred on the sources' centre;
    sources padded with zero forces (at the centre) to whole blocks."""
    centre = sources.mean(axis=0)
    n = len(sources)
    npad = -(-n // MIXED_BLOCK) * MIXED_BLOCK
    s = np.zeros((3, npad), dtype=np.float32)
    f = np.zeros((3, npad), dtype=np.float32)
    s[:, :n] = (sources - centre).T
    f[:, :n] = forces.T
    t = np.ascontiguousarray((targets - centre).T, dtype=np.float32)
    return s, f, t


def _check_precision(precision):
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(map(repr, PRECISIONS))}, "
                         f"got {precision!r}")


def _check(name, a, shape_last=3):
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != shape_last:
        raise ValueError(f"{name} must have shape (n, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def _prepare(sources, forces, targets, mu):
    sources = _check("sources", sources)
    forces = _check("forces", forces)
    if forces.shape != sources.shape:
        raise ValueError(f"forces must have the shape of sources {sources.shape}, got {forces.shape}")
    targets = sources if targets is None else _check("targets", targets)
    if not (np.isfinite(mu) and mu > 0):
        raise ValueError(f"mu must be a positive finite number, got {mu!r}")
    return sources, forces, targets


def stokeslet_sum(sources, forces, targets=None, *, mu=1.0, precision="float64"):
    """Velocity ``(K, 3)`` induced at ``targets`` by point forces (fast kernel).

    Parameters
    ----------
    sources : (N, 3) float64
        Positions of the point forces.
    forces : (N, 3) float64
        Forces exerted on the fluid (force units, e.g. ``f_j A_j``).
    targets : (K, 3) float64, optional
        Evaluation points; the sources themselves when omitted.
    mu : float
        Viscosity.
    precision : {"float64", "mixed"}
        ``"mixed"``: float32 pair terms on re-centred coordinates, float64
        accumulation of float32 block sums (module docstring); about 3 to 5
        times faster, error ``~ eps32 sum_j |J F_j|``.

    Returns
    -------
    (K, 3) float64, ``1/(8 pi mu) sum_j J(x_k - y_j) F_j`` skipping zero distances.
    """
    _check_precision(precision)
    sources, forces, targets = _prepare(sources, forces, targets, mu)
    if precision == "mixed":
        s, f, t = _mixed_inputs(sources, forces, targets)
        u = np.empty(t.shape)
        _stokeslet_soa_mixed(s[0], s[1], s[2], f[0], f[1], f[2],
                             t[0], t[1], t[2], u[0], u[1], u[2])
        return u.T / (8.0 * np.pi * mu)
    s = np.ascontiguousarray(sources.T)
    f = np.ascontiguousarray(forces.T)
    t = np.ascontiguousarray(targets.T)
    u = np.empty_like(t)
    _stokeslet_soa(s[0], s[1], s[2], f[0], f[1], f[2], t[0], t[1], t[2], u[0], u[1], u[2])
    return u.T / (8.0 * np.pi * mu)


def stokeslet_sum_direct(sources, forces, targets=None, *, mu=1.0, precision="float64",
                         block=256):
    """Direct NumPy twin of :func:`stokeslet_sum` (same signature and result).

    Plain broadcasting over blocks of targets; used by tests and benchmarks as
    the reference. ``precision="mixed"``: the pair terms in float32 on the
    same re-centred float32 coordinates, summed per target in float64.
    """
    _check_precision(precision)
    sources, forces, targets = _prepare(sources, forces, targets, mu)
    if precision == "mixed":
        return _direct_mixed(sources, forces, targets, block) / (8.0 * np.pi * mu)
    out = np.empty((len(targets), 3))
    for a in range(0, len(targets), block):
        d = targets[a:a + block, None, :] - sources[None, :, :]        # (B, N, 3)
        r = np.sqrt(np.einsum("bnd,bnd->bn", d, d))
        with np.errstate(divide="ignore", invalid="ignore"):
            rinv = np.where(r > 0, 1.0 / r, 0.0)
        fd = np.einsum("bnd,nd->bn", d, forces)
        out[a:a + block] = rinv @ forces + np.einsum("bn,bnd->bd", fd * rinv**3, d)
    return out / (8.0 * np.pi * mu)


def _direct_mixed(sources, forces, targets, block):
    """``sum_j J F_j`` with float32 pair terms on re-centred float32 coordinates."""
    centre = sources.mean(axis=0)
    src = (sources - centre).astype(np.float32)
    frc = forces.astype(np.float32)
    tgt = (targets - centre).astype(np.float32)
    out = np.empty((len(targets), 3))
    one, zero = np.float32(1.0), np.float32(0.0)
    for a in range(0, len(targets), block):
        d = tgt[a:a + block, None, :] - src[None, :, :]                  # (B, N, 3) float32
        r2 = np.einsum("bnd,bnd->bn", d, d)
        rinv = np.where(r2 > zero, one / np.sqrt(np.where(r2 > zero, r2, one)), zero)
        fr = np.einsum("bnd,nd->bn", d, frc) * rinv * rinv
        terms = (frc[None, :, :] + fr[:, :, None] * d) * rinv[:, :, None]  # (B, N, 3) float32
        out[a:a + block] = terms.sum(axis=1, dtype=np.float64)
    return out
