"""Stokeslet sums: the far field of the single layer (docs/model.md section 4).

``cpu`` holds the Numba kernels for all CPU cores and their direct NumPy
twins; ``cuda`` their CUDA twins (the optional extra ``.[cuda]``, imported only
when asked for); ``far_field`` the per-problem operator that picks one of them.
"""

from .cpu import stokeslet_sum_direct
from .cpu import stokeslet_sum as _cpu_stokeslet_sum
from .far_field import BACKENDS, FarField, backend_problem, make_far_field

__all__ = ["stokeslet_sum", "stokeslet_sum_direct", "FarField", "make_far_field",
           "backend_problem", "BACKENDS"]


def stokeslet_sum(sources, forces, targets=None, *, mu=1.0, precision="float64", backend="cpu"):
    """Velocity ``(K, 3)`` induced at ``targets`` by point forces, on ``backend``.

    ``backend`` is ``"cpu"`` (:func:`capswim.kernels.cpu.stokeslet_sum`, the
    default) or ``"cuda"`` (:func:`capswim.kernels.cuda.stokeslet_sum`, on
    the current CUDA device); same arguments and result otherwise: ``sources
    (N, 3)``, ``forces (N, 3)`` on the fluid, ``targets (K, 3)`` (default the
    sources), viscosity ``mu``, ``precision`` ``"float64"`` or ``"mixed"``.
    """
    if backend == "cpu":
        if precision == "float64":
            return _cpu_stokeslet_sum(sources, forces, targets, mu=mu)
        return _cpu_stokeslet_sum(sources, forces, targets, mu=mu, precision=precision)
    if backend == "cuda":
        import capswim.kernels.cuda as cuda

        return cuda.stokeslet_sum(sources, forces, targets, mu=mu, precision=precision)
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
