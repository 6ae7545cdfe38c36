"""The parameter objects: one frozen dataclass per section, its fields from the key table.

Each section's class (:class:`CapsuleParams`, ...) has one field per row of
:data:`capswim.config.keys.KEYS`, in the table's order, typed by the row's
rule, and the derived quantities the physics needs as properties (units of
docs/model.md section 1: ``a_s``, ``U0``, ``mu = 1``). :class:`Config` holds
the seven sections and the preset's name. Values are stored as written
(vectors unnormalised, so that a configuration written by
:func:`capswim.config.config_to_toml` reads back equal).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .keys import SECTIONS, keys_of
from .presets import DEFAULT_PRESET

__all__ = ["CapsuleParams", "SquirmerParams", "RepulsionParams", "FieldParams", "FlowParams",
           "RunParams", "NumericsParams", "Config", "SECTION_CLASSES", "MIN_START_GAP",
           "initial_position"]

#: Smallest clearance ``a_c - (|x_g| + a_s)`` (in ``a_s``) between the squirmer
#: and the undeformed capsule at t = 0 (docs/model.md section 1: "fits inside the
#: capsule with a gap"). With a_c = 4, a_s = 1 it admits |theta_deg| <= 46.4688.
MIN_START_GAP = 0.1


def _params(name: str, section: str, methods: type, title: str) -> type:
    """The frozen dataclass ``name`` of ``section``: the table's rows as fields (required,
    in order), ``methods``' properties, and a docstring listing each field's meaning."""
    rows = keys_of(section)
    lines = [f"``{k.name}``{f' ({k.unit})' if k.unit else ''}: {k.meaning}" for k in rows]
    doc = title + "\n\nFields (docs/config.md):\n\n" + "\n".join(f"- {ln}" for ln in lines)
    return dataclasses.make_dataclass(
        name, [(k.name, k.rule.annotation) for k in rows], bases=(methods,), frozen=True,
        namespace={"__doc__": doc, "__module__": __name__, "__qualname__": name})


class _Capsule:
    @property
    def shear_modulus(self) -> float:
        """G_s = 1 / Ca in code units (mu = U0 = a_s = 1)."""
        return 1.0 / self.Ca

    @property
    def bending_modulus(self) -> float:
        """E_b = bending * G_s * l^2: ``bending / Ca`` with ``l = a_s = 1`` (the length
        unit), ``bending * a_c^2 / Ca`` with ``bending_length = "capsule"``."""
        length = self.radius if self.bending_length == "capsule" else 1.0
        return self.bending * length ** 2 / self.Ca

    @property
    def damage_threshold_energy(self) -> float:
        """Y_D = damage_threshold * G_s: energy per reference area where damage starts."""
        return self.damage_threshold * self.shear_modulus

    @property
    def damage_hardening_energy(self) -> float:
        """Y_C = damage_hardening * G_s: energy per reference area from onset to full damage."""
        return self.damage_hardening * self.shear_modulus


class _Squirmer:
    @property
    def B2(self) -> float:
        """Second slip mode B2 = beta * B1."""
        return self.beta * self.B1

    @property
    def swimming_speed(self) -> float:
        """Free-swimming speed 2 B1 / 3 (docs/model.md section 3)."""
        return 2.0 * self.B1 / 3.0


class _Repulsion:
    def strength(self, Ca: float) -> float:
        """The law's ``alpha1`` in code units (``mu U0``): ``alpha1``, or ``alpha1 / Ca``
        with ``force_unit = "elastic"`` (``alpha1`` in ``G_s = mu U0 / Ca``)."""
        return self.alpha1 / Ca if self.force_unit == "elastic" else self.alpha1


class _Field:
    @property
    def unit_direction(self) -> np.ndarray:
        """The static field direction b as a unit vector, ``(3,)``."""
        v = np.asarray(self.direction, dtype=float)
        return v / np.linalg.norm(v)


CapsuleParams = _params("CapsuleParams", "capsule", _Capsule,
                        "The elastic capsule (docs/model.md section 2).")
SquirmerParams = _params("SquirmerParams", "squirmer", _Squirmer,
                         "The squirmer (docs/model.md section 3); ``U0 = 2 B1 / 3``.")
RepulsionParams = _params("RepulsionParams", "repulsion", _Repulsion,
                          "Short-range repulsion between squirmer and membrane (docs/model.md "
                          "section 5): ``F = alpha1 alpha2 exp(-alpha2 r) / (1 - exp(-alpha2 "
                          "r)) d``.")
FieldParams = _params("FieldParams", "field", _Field,
                      "External magnetic field (docs/model.md section 6): torque ``A_m e x b``.")
FlowParams = _params("FlowParams", "flow", object,
                     "Background flow (docs/model.md section 4).")
RunParams = _params("RunParams", "run", object,
                    "Time stepping and outputs, in simulated time ``a_s / U0``.")
NumericsParams = _params("NumericsParams", "numerics", object,
                         "Numerical settings (docs/model.md section 4, quadrature).")

#: The class of each section.
SECTION_CLASSES: dict[str, type] = dict(zip(SECTIONS, (
    CapsuleParams, SquirmerParams, RepulsionParams, FieldParams, FlowParams, RunParams,
    NumericsParams)))


@dataclasses.dataclass(frozen=True)
class Config:
    """A fully resolved, checked configuration. Build it with :func:`capswim.config.load_config`."""

    capsule: CapsuleParams
    squirmer: SquirmerParams
    repulsion: RepulsionParams
    field: FieldParams
    flow: FlowParams
    run: RunParams
    numerics: NumericsParams
    preset: str = DEFAULT_PRESET

    def initial_position(self) -> np.ndarray:
        """Squirmer centre x_g(0), ``(3,)`` in a_s.

        ``squirmer.position`` when set, else ``(0, a_c sin(theta), 0)`` with
        ``a_c = capsule.radius`` and ``theta = squirmer.theta_deg``
        (docs/model.md section 1).
        """
        return initial_position(self.capsule.radius, self.squirmer)

    def initial_orientation(self) -> np.ndarray:
        """Squirmer orientation e(0): ``squirmer.orientation`` normalised, ``(3,)``."""
        v = np.asarray(self.squirmer.orientation, dtype=float)
        return v / np.linalg.norm(v)


def initial_position(capsule_radius: float, squirmer) -> np.ndarray:
    """The squirmer's start ``(3,)`` in a_s: its ``position``, else ``(0, a_c sin(theta), 0)``."""
    if squirmer.position is not None:
        return np.asarray(squirmer.position, dtype=float)
    theta = math.radians(squirmer.theta_deg)
    return np.array([0.0, capsule_radius * math.sin(theta), 0.0])
