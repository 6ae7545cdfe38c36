"""The far-field operator of a problem: its Stokeslet sums on one backend, in one precision.

A problem chooses its backend (``numerics.backend``: ``"cpu"`` or ``"cuda"``),
precision (``numerics.precision``) and device (``numerics.device``) once, in
``make_problem``, through :func:`make_far_field`; every far-field sum of a
stage (capsule on capsule, capsule on squirmer, squirmer on capsule) then
goes through the returned :class:`FarField` (docs/model.md section 4).

A :class:`FarField` is called like :func:`capswim.kernels.stokeslet_sum`
(``far(sources, forces, targets=None, *, mu)``). For a rigid body whose
body-frame nodes ``b`` were given at construction (the squirmer),
``far.from_rigid(centre, rotation)`` and ``far.onto_rigid(centre, rotation)``
return operators of the same signature in which the body is the source or
the target set: on the CUDA backend its nodes stay on the device and only the
pose ``x = c + R b`` moves per stage (the positions passed for the body are
then not read: they must be the body at that pose); on the CPU they are the
plain sum.
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import numpy as np

import capswim.kernels.cpu as cpu

__all__ = ["FarField", "make_far_field", "backend_problem", "BACKENDS"]

#: The backends of the far-field sums.
BACKENDS = ("cpu", "cuda")


def backend_problem(backend: str, device: int = 0) -> str | None:
    """Why ``backend`` cannot run here (what is missing and how to install it), or None.

    An unknown backend's reason names the known ones (:data:`BACKENDS`). The
    configuration turns a reason into its error (:func:`capswim.config.check_backend`).
    """
    if backend not in BACKENDS:
        return f"unknown backend {backend!r} (expected one of {', '.join(map(repr, BACKENDS))})"
    if backend == "cpu":
        return None
    import capswim.kernels.cuda as cuda

    return cuda.unavailable_reason(device)


def _cpu_sum(precision: str) -> Callable:
    if precision == "float64":
        return cpu.stokeslet_sum

    def mixed(sources, forces, targets=None, *, mu=1.0):
        return cpu.stokeslet_sum(sources, forces, targets, mu=mu, precision=precision)

    return mixed


@dataclasses.dataclass(frozen=True, eq=False)
class FarField:
    """Stokeslet sums on ``backend`` in ``precision`` (build with :func:`make_far_field`).

    backend : "cpu" | "cuda"
    precision : "float64" | "mixed"
    device : int                  CUDA device index (unused on the CPU)
    rigid_nodes : (K, 3) | None   body-frame nodes of the rigid body (the squirmer)
    """

    backend: str
    precision: str
    device: int = 0
    rigid_nodes: np.ndarray | None = None
    _rigid: Any = dataclasses.field(default=None, repr=False)

    def __call__(self, sources, forces, targets=None, *, mu: float = 1.0) -> np.ndarray:
        """``(K, 3)`` velocity of point ``forces (N, 3)`` at ``sources (N, 3)``, at ``targets``."""
        if self.backend == "cpu":
            return _cpu_sum(self.precision)(sources, forces, targets, mu=mu)
        import capswim.kernels.cuda as cuda

        cuda.use_device(self.device)
        return cuda.stokeslet_sum(sources, forces, targets, mu=mu, precision=self.precision)

    def from_rigid(self, centre, rotation) -> Callable:
        """The sum with the rigid body at pose ``(centre (3,), rotation (3, 3))`` as the sources."""
        if self._rigid is None:
            return self

        def far(sources, forces, targets=None, *, mu: float = 1.0):
            import capswim.kernels.cuda as cuda

            cuda.use_device(self.device)
            sources, forces, targets = cpu._prepare(sources, forces, targets, mu)
            return self._rigid.sum_from(forces, centre, rotation, targets, mu=mu,
                                        precision=self.precision)

        return far

    def onto_rigid(self, centre, rotation) -> Callable:
        """The sum with the rigid body at pose ``(centre (3,), rotation (3, 3))`` as the targets."""
        if self._rigid is None:
            return self

        def far(sources, forces, targets=None, *, mu: float = 1.0):
            import capswim.kernels.cuda as cuda

            cuda.use_device(self.device)
            sources, forces, targets = cpu._prepare(sources, forces, targets, mu)
            return self._rigid.sum_onto(sources, forces, centre, rotation, mu=mu,
                                        precision=self.precision)

        return far


def make_far_field(backend: str = "cpu", *, precision: str = "float64", device: int = 0,
                   rigid_nodes=None) -> FarField:
    """The far-field operator of a problem (module docstring).

    ``rigid_nodes (K, 3)``: the body-frame nodes of a rigid body (the
    squirmer's), uploaded once to the device on the CUDA backend. Raises
    ValueError with the reason when the backend cannot run here
    (:func:`backend_problem`).
    """
    reason = backend_problem(backend, device)
    if reason is not None:
        raise ValueError(f"backend {backend!r} cannot run here: {reason}")
    rigid = None
    if backend == "cuda":
        import capswim.kernels.cuda as cuda

        if precision not in cuda.PRECISIONS:
            raise ValueError(f"precision must be one of {cuda.PRECISIONS}, got {precision!r}")
        cuda.use_device(device)
        if rigid_nodes is not None:
            rigid = cuda.DeviceBody(rigid_nodes)
    nodes = None if rigid_nodes is None else np.asarray(rigid_nodes, dtype=np.float64)
    return FarField(backend=backend, precision=precision, device=int(device), rigid_nodes=nodes,
                    _rigid=rigid)
