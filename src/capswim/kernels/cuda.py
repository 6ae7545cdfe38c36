"""Free-space Stokeslet sums on an NVIDIA GPU (Numba CUDA), the twin of :mod:`.cpu`.

The same sum as :func:`capswim.kernels.cpu.stokeslet_sum` (docs/model.md
section 4)::

    u(x_k) = 1/(8 pi mu) sum_j J(x_k - y_j) F_j,   J(r) = I/|r| + r r^T/|r|^3

skipping pairs at zero distance. One thread per target; the sources pass
through shared memory in tiles of :data:`TPB` (positions and forces loaded
once per block and read by all its threads). When the targets alone give too
few blocks to fill the card (a few hundred squirmer nodes), the sources are
also split over a second grid dimension and the partial sums added with
atomics (float64, so the order changes only the last bits).

Positions may come in a body frame with a pose ``x = c + R b`` applied on the
device (``source_pose`` / ``target_pose``), so that a rigid body's fixed
body-frame nodes stay on the device and only its pose (12 numbers) moves per
stage (:class:`DeviceBody`).

Precision (``precision=``):

- ``"float64"``: every operation in float64, equal to the CPU kernel to
  rounding (~1e-15 relative to the largest velocity);
- ``"mixed"``: the pair terms in float32 on coordinates re-centred on the
  sources' centre (the mean of the source positions, subtracted in float64
  before the cast, so the float32 differences keep their relative accuracy
  in a body far from the origin); float32 partial sums over one tile of
  :data:`TPB` sources, added to a float64 accumulator per target, so the
  error stays at float32 rounding relative to the sum, independent of N.

This module imports ``numba.cuda`` (the ``numba-cuda`` package, the extra
``pip install -e ".[cuda]"``) when first used. Without a GPU, Numba's CUDA
simulator (``NUMBA_ENABLE_CUDASIM=1``, no CUDA toolkit needed) runs the same
kernels in Python, slowly: small sizes only.
"""

from __future__ import annotations

import math
import os

import numpy as np

from .cpu import _prepare

__all__ = ["stokeslet_sum", "DeviceBody", "unavailable_reason", "use_device", "compile_ptx", "TPB",
           "PRECISIONS", "INSTALL_HINT", "DEVICE_HINT"]

#: Threads per block and sources per shared-memory tile.
TPB = 128

#: Precision modes of the kernels (the same names as the CPU kernels').
PRECISIONS = ("float64", "mixed")

INSTALL_HINT = 'install it with pip install -e ".[cuda]"'
DEVICE_HINT = ("run on a machine with an NVIDIA GPU and its driver, or set NUMBA_ENABLE_CUDASIM=1 "
               "for Numba's (slow) CUDA simulator")

_IDENTITY_POSE = np.array([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0])

_kernels = None
cuda = None     # numba.cuda once the kernels are built (a module global, as the simulator needs)


def _cuda():
    """``numba.cuda``, with the simulator when ``NUMBA_ENABLE_CUDASIM=1`` is set now."""
    if os.environ.get("NUMBA_ENABLE_CUDASIM", "0") not in ("", "0"):
        import numba.core.config as numba_config

        if not numba_config.ENABLE_CUDASIM:     # set after numba was imported
            numba_config.reload_config()
    from numba import cuda

    return cuda


def unavailable_reason(device: int = 0) -> str | None:
    """Why ``device`` cannot run the CUDA kernels and what to do, or None when it can.

    Checks that ``numba-cuda`` is installed (the built-in ``numba.cuda`` of
    old Numba releases is not used), that a GPU (or the simulator) is
    available, and that ``device`` is one of its indices.
    """
    try:
        import numba_cuda  # noqa: F401  (the maintained CUDA target)
    except ImportError:
        return f"the numba-cuda package is not installed ({INSTALL_HINT})"
    try:
        cuda = _cuda()
        if not cuda.is_available():
            return f"no CUDA device is available: no NVIDIA GPU or driver found ({DEVICE_HINT})"
        count = len(cuda.gpus)
    except Exception as exc:  # noqa: BLE001 - any driver failure is a reason
        return f"the CUDA driver failed: {type(exc).__name__}: {exc} ({DEVICE_HINT})"
    if not 0 <= device < count:
        return (f"device {device} does not exist: {count} CUDA device(s) here, "
                f"numerics.device from 0 to {count - 1}")
    return None


def use_device(device: int = 0) -> None:
    """Make ``device`` (an index into ``numba.cuda.gpus``) current in this thread."""
    cuda = _cuda()
    if getattr(cuda.get_current_device(), "id", 0) != device:     # the simulator has one, no id
        cuda.select_device(device)


def _build():
    """Compile (lazily, once) the float64 and mixed kernels."""
    global _kernels, cuda
    if _kernels is not None:
        return _kernels
    cuda = _cuda()
    from numba import float32, float64

    tile = TPB
    one32 = np.float32(1.0)
    zero32 = np.float32(0.0)
    if _simulated():
        def rsqrt32(x):
            return one32 / float32(math.sqrt(x))
    else:                       # one hardware instruction (rsqrt.approx.f32)
        from numba.cuda import libdevice

        rsqrt32 = libdevice.rsqrtf

    @cuda.jit(device=True, inline="always")
    def posed(prm, o, b, i):
        """``c + R b_i`` for the pose ``prm[o:o+12]`` (R row-major, then c)."""
        bx = b[0, i]
        by = b[1, i]
        bz = b[2, i]
        return (prm[o + 9] + (prm[o] * bx + prm[o + 1] * by + prm[o + 2] * bz),
                prm[o + 10] + (prm[o + 3] * bx + prm[o + 4] * by + prm[o + 5] * bz),
                prm[o + 11] + (prm[o + 6] * bx + prm[o + 7] * by + prm[o + 8] * bz))

    @cuda.jit
    def zero(out):
        k = cuda.grid(1)
        if k < out.shape[1]:
            out[0, k] = 0.0
            out[1, k] = 0.0
            out[2, k] = 0.0

    @cuda.jit
    def sum64(src, frc, tgt, prm, chunk, out):
        sh = cuda.shared.array((6, tile), float64)
        tid = cuda.threadIdx.x
        k = cuda.blockIdx.x * tile + tid
        n = src.shape[1]
        start = cuda.blockIdx.y * chunk
        stop = min(n, start + chunk)
        xk = 0.0
        yk = 0.0
        zk = 0.0
        if k < tgt.shape[1]:
            xk, yk, zk = posed(prm, 12, tgt, k)
        ax = 0.0
        ay = 0.0
        az = 0.0
        for base in range(start, stop, tile):
            j = base + tid
            if j < stop:
                sx, sy, sz = posed(prm, 0, src, j)
                sh[0, tid] = sx
                sh[1, tid] = sy
                sh[2, tid] = sz
                sh[3, tid] = frc[0, j]
                sh[4, tid] = frc[1, j]
                sh[5, tid] = frc[2, j]
            cuda.syncthreads()
            for jj in range(min(tile, stop - base)):
                dx = xk - sh[0, jj]
                dy = yk - sh[1, jj]
                dz = zk - sh[2, jj]
                fx = sh[3, jj]
                fy = sh[4, jj]
                fz = sh[5, jj]
                r2 = dx * dx + dy * dy + dz * dz
                nz = r2 > 0.0
                rinv = 1.0 / math.sqrt(r2 if nz else 1.0)
                rinv = rinv if nz else 0.0
                fr = (dx * fx + dy * fy + dz * fz) * rinv * rinv
                ax += (fx + fr * dx) * rinv
                ay += (fy + fr * dy) * rinv
                az += (fz + fr * dz) * rinv
            cuda.syncthreads()
        if k < tgt.shape[1]:
            if cuda.gridDim.y == 1:
                out[0, k] = ax
                out[1, k] = ay
                out[2, k] = az
            else:
                cuda.atomic.add(out, (0, k), ax)
                cuda.atomic.add(out, (1, k), ay)
                cuda.atomic.add(out, (2, k), az)

    @cuda.jit(fastmath=True)
    def sum_mixed(src, frc, tgt, prm, chunk, out):
        sh = cuda.shared.array((6, tile), float32)
        tid = cuda.threadIdx.x
        k = cuda.blockIdx.x * tile + tid
        n = src.shape[1]
        start = cuda.blockIdx.y * chunk
        stop = min(n, start + chunk)
        xk = zero32
        yk = zero32
        zk = zero32
        if k < tgt.shape[1]:
            px, py, pz = posed(prm, 12, tgt, k)
            xk = float32(px - prm[24])
            yk = float32(py - prm[25])
            zk = float32(pz - prm[26])
        ax = 0.0
        ay = 0.0
        az = 0.0
        for base in range(start, stop, tile):
            j = base + tid
            if j < stop:
                sx, sy, sz = posed(prm, 0, src, j)
                sh[0, tid] = float32(sx - prm[24])
                sh[1, tid] = float32(sy - prm[25])
                sh[2, tid] = float32(sz - prm[26])
                sh[3, tid] = float32(frc[0, j])
                sh[4, tid] = float32(frc[1, j])
                sh[5, tid] = float32(frc[2, j])
            cuda.syncthreads()
            bx = zero32
            by = zero32
            bz = zero32
            for jj in range(min(tile, stop - base)):
                dx = xk - sh[0, jj]
                dy = yk - sh[1, jj]
                dz = zk - sh[2, jj]
                fx = sh[3, jj]
                fy = sh[4, jj]
                fz = sh[5, jj]
                r2 = dx * dx + dy * dy + dz * dz
                nz = r2 > zero32
                rinv = rsqrt32(r2 if nz else one32)
                rinv = rinv if nz else zero32
                fr = (dx * fx + dy * fy + dz * fz) * rinv * rinv
                bx += (fx + fr * dx) * rinv
                by += (fy + fr * dy) * rinv
                bz += (fz + fr * dz) * rinv
            ax += float64(bx)
            ay += float64(by)
            az += float64(bz)
            cuda.syncthreads()
        if k < tgt.shape[1]:
            if cuda.gridDim.y == 1:
                out[0, k] = ax
                out[1, k] = ay
                out[2, k] = az
            else:
                cuda.atomic.add(out, (0, k), ax)
                cuda.atomic.add(out, (1, k), ay)
                cuda.atomic.add(out, (2, k), az)

    _kernels = {"float64": sum64, "mixed": sum_mixed, "zero": zero}
    return _kernels


def _simulated() -> bool:
    import numba.core.config as numba_config

    return bool(numba_config.ENABLE_CUDASIM)


def compile_ptx(cc=(9, 0)) -> dict[str, str]:
    """PTX of both kernels for compute capability ``cc``, without a device (needs NVVM).

    A check that the real compiler accepts the kernels, on a machine without
    a GPU but with the CUDA toolkit's NVVM (e.g. ``pip install
    "numba-cuda[cu12]"``); not under the simulator.
    """
    cuda = _cuda()
    from numba import float64, int64

    a2, a1 = float64[:, :], float64[:]
    kernels = _build()
    sigs = {"float64": (a2, a2, a2, a1, int64, a2),
            "mixed": (a2, a2, a2, a1, int64, a2)}
    return {name: cuda.compile_ptx(kernels[name].py_func, sigs[name], cc=cc,
                                   fastmath=name == "mixed")[0] for name in sigs}


def _multiprocessors(cuda) -> int:
    try:
        return int(cuda.get_current_device().MULTIPROCESSOR_COUNT)
    except Exception:  # noqa: BLE001 - the simulator has no such attribute
        return 1


def _launch(precision, d_src, d_frc, spose, d_tgt, tpose, centre, n_targets):
    """Run one sum on device arrays; returns the unscaled ``(3, K)`` sum on the host.

    ``spose``, ``tpose`` (12,): the poses of the sources and the targets;
    ``centre`` (3,): the re-centring of the mixed mode. They travel as one
    small array; the output is zeroed on the device when the sources are split.
    """
    cuda = _cuda()
    kernels = _build()
    n = d_src.shape[1]
    kblocks = max(1, -(-n_targets // TPB))
    # split the sources when the targets alone give fewer than 4 blocks per multiprocessor
    want = 4 * _multiprocessors(cuda)
    splits = 1 if kblocks >= want else min(max(1, -(-n // TPB)), -(-want // kblocks))
    chunk = -(-max(n, 1) // splits)
    chunk = -(-chunk // TPB) * TPB
    splits = max(1, -(-n // chunk))
    out = cuda.device_array((3, n_targets), dtype=np.float64)
    if splits > 1:
        kernels["zero"][kblocks, TPB](out)
    prm = cuda.to_device(np.concatenate([spose, tpose, np.asarray(centre, dtype=np.float64)]))
    kernels[precision][(kblocks, splits), TPB](d_src, d_frc, d_tgt, prm, chunk, out)
    return out.copy_to_host()


def _check_precision(precision):
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")


def _soa(cuda, a):
    return cuda.to_device(np.ascontiguousarray(np.asarray(a, dtype=np.float64).T))


def stokeslet_sum(sources, forces, targets=None, *, mu=1.0, precision="float64"):
    """Velocity ``(K, 3)`` induced at ``targets`` by point forces, on the current CUDA device.

    Same arguments and result as :func:`capswim.kernels.cpu.stokeslet_sum`:
    ``sources (N, 3)`` positions, ``forces (N, 3)`` forces on the fluid
    (force units), ``targets (K, 3)`` (default: the sources), viscosity
    ``mu``; returns ``1/(8 pi mu) sum_j J(x_k - y_j) F_j`` skipping zero
    distances. ``precision`` is ``"float64"`` or ``"mixed"`` (module docstring).
    Everything moves to the device and back on each call; a problem that
    keeps node data on the device uses :class:`DeviceBody`.
    """
    _check_precision(precision)
    sources, forces, targets = _prepare(sources, forces, targets, mu)
    cuda = _cuda()
    d_src = _soa(cuda, sources)
    d_tgt = d_src if targets is sources else _soa(cuda, targets)
    centre = sources.mean(axis=0) if len(sources) else np.zeros(3)
    u = _launch(precision, d_src, _soa(cuda, forces), _IDENTITY_POSE, d_tgt, _IDENTITY_POSE,
                centre, len(targets))
    return u.T / (8.0 * np.pi * mu)


class DeviceBody:
    """A rigid body's body-frame nodes ``b (N, 3)``, kept on the current device.

    Its lab positions are ``x = c + R b`` for a pose (``centre (3,)``,
    ``rotation (3, 3)`` body -> lab), applied inside the kernels, so a stage
    moves only the pose and the forces. Build it once per problem.
    """

    def __init__(self, body_nodes):
        cuda = _cuda()
        self.body_nodes = np.asarray(body_nodes, dtype=np.float64)
        self.device_nodes = _soa(cuda, self.body_nodes)

    @staticmethod
    def pose(centre, rotation) -> np.ndarray:
        """The kernels' pose vector ``(12,)``: ``R`` row-major, then ``c``."""
        return np.concatenate([np.asarray(rotation, dtype=np.float64).ravel(),
                               np.asarray(centre, dtype=np.float64)])

    def sum_from(self, forces, centre, rotation, targets, *, mu=1.0, precision="float64"):
        """Velocity ``(K, 3)`` at lab ``targets`` of point ``forces (N, 3)`` on the posed body."""
        _check_precision(precision)
        forces = np.asarray(forces, dtype=np.float64)
        targets = np.asarray(targets, dtype=np.float64)
        cuda = _cuda()
        u = _launch(precision, self.device_nodes, _soa(cuda, forces),
                    self.pose(centre, rotation), _soa(cuda, targets), _IDENTITY_POSE,
                    np.asarray(centre, dtype=np.float64), len(targets))
        return u.T / (8.0 * np.pi * mu)

    def sum_onto(self, sources, forces, centre, rotation, *, mu=1.0, precision="float64"):
        """Velocity ``(N, 3)`` at the posed body's nodes of point ``forces`` at lab ``sources``."""
        _check_precision(precision)
        sources = np.asarray(sources, dtype=np.float64)
        cuda = _cuda()
        u = _launch(precision, _soa(cuda, sources), _soa(cuda, forces), _IDENTITY_POSE,
                    self.device_nodes, self.pose(centre, rotation),
                    sources.mean(axis=0), len(self.body_nodes))
        return u.T / (8.0 * np.pi * mu)
