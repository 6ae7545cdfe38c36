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

__all__ = ["FarField", "make_far_field", "check_backend", "BACKENDS"]

#: The backends of the far-field sums.
BACKENDS = ("cpu", "cuda")


def check_backend(backend: str, device: int = 0) -> None:
    """Raise :class:`capswim.config.ConfigError` when ``backend`` cannot run here.

    The message names what is missing and how to install it (exit status 2
    on the command line).
    """
    from ..config import ConfigError

    if backend not in BACKENDS:
        raise ConfigError(f"numerics.backend = {backend!r} is not allowed: expected one of "
                          + ", ".join(repr(b) for b in BACKENDS))
    if backend == "cpu":
        return
    import capswim.kernels.cuda as cuda

    reason = cuda.unavailable_reason(device)
    if reason is not None:
        raise ConfigError(f"numerics.backend = 'cuda' (numerics.device = {device}) cannot run "
                          f"here: {reason}; or set numerics.backend = 'cpu'")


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
    :class:`capswim.config.ConfigError` when the backend cannot run here
    (:func:`check_backend`).
    """
    check_backend(backend, device)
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
