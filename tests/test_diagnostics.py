"""Diagnostics: inertia ellipsoid, Taylor deformation, damage, drifts, gaps."""

import math

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from capswim.diagnostics import (
    area_drift,
    ellipsoid_axes,
    max_damage,
    sphere_gap,
    taylor_deformation,
    volume_drift,
    volume_moments,
)
from capswim.mesh import Mesh, icosphere


def _rot_z(deg):
    t = math.radians(deg)
    return np.array([[math.cos(t), -math.sin(t), 0.0], [math.sin(t), math.cos(t), 0.0],
                     [0.0, 0.0, 1.0]])


def _rot_x(deg):
    t = math.radians(deg)
    return np.array([[1.0, 0.0, 0.0], [0.0, math.cos(t), -math.sin(t)],
                     [0.0, math.sin(t), math.cos(t)]])


def _ellipsoid(axes, rotation=np.eye(3), shift=(0.0, 0.0, 0.0), level=3):
    """Icosphere scaled to semi-axes ``axes``, rotated, shifted.

    The icosphere's second moments are isotropic (icosahedral symmetry), so
    the scaled polyhedron's moments are exactly those of an ellipsoid with
    the ratio of axes ``axes``."""
    m = icosphere(level)
    return m.with_nodes(m.nodes @ np.diag(axes) @ rotation.T + np.asarray(shift))


def _box(sides, rotation=np.eye(3), shift=(0.0, 0.0, 0.0)):
    """A closed, outward triangulated box of the given side lengths."""
    corners = np.array([[i, j, k] for i in (-0.5, 0.5) for j in (-0.5, 0.5) for k in (-0.5, 0.5)])
    faces = ConvexHull(corners).simplices.astype(np.int64)
    x = corners[faces]
    outward = np.einsum("md,md->m", np.cross(x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]), x.mean(axis=1))
    faces[outward < 0] = faces[outward < 0][:, ::-1]
    return Mesh(corners * np.asarray(sides) @ rotation.T + np.asarray(shift), faces)


def test_second_moments_of_a_box_are_exact():
    sides = np.array([2.0, 1.0, 0.5])
    R = _rot_z(25.0) @ _rot_x(-40.0)
    box = _box(sides, R, shift=(1.0, -2.0, 0.5))
    V, c, M = volume_moments(box)
    assert V == pytest.approx(1.0, rel=1e-14)
    np.testing.assert_allclose(c, [1.0, -2.0, 0.5], atol=1e-14)
    # integral x_i^2 over a box of side s: V s^2 / 12, rotated as a tensor
    np.testing.assert_allclose(M, R @ np.diag(V * sides ** 2 / 12.0) @ R.T, atol=1e-14)
    np.testing.assert_allclose(ellipsoid_axes(box), np.sqrt(5.0 / 12.0) * sides, rtol=1e-13)
    # unrotated box in the shear plane: L/B = 2, D12 = 1/3, long axis along x
    D12, angle = taylor_deformation(_box(sides))
    assert D12 == pytest.approx(1.0 / 3.0, rel=1e-13)
    assert angle == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("theta", [0.0, 30.0, 45.0, -45.0, -80.0, 89.0, 90.0, 120.0, -135.0])
def test_taylor_deformation_of_rotated_ellipsoids(theta):
    a, b, c = 1.6, 0.8, 0.65
    mesh = _ellipsoid((a, b, c), _rot_z(theta), shift=(0.3, -1.2, 2.0))
    D12, angle = taylor_deformation(mesh)
    assert D12 == pytest.approx((a - b) / (a + b), rel=1e-12)
    # the long axis is a line: compare modulo 180 deg (at +-90 rounding may
    # land on either side of the branch cut)
    assert abs((angle - theta + 90.0) % 180.0 - 90.0) < 1e-10
    assert -90.0 < angle <= 90.0
    if abs(abs(theta) - 90.0) > 1.0:                     # away from the cut: the value itself
        assert angle == pytest.approx((theta + 90.0) % 180.0 - 90.0, abs=1e-10)


def test_taylor_deformation_long_axis_along_y_and_small_deformation():
    D12, angle = taylor_deformation(_ellipsoid((0.9, 1.1, 1.0)))
    assert D12 == pytest.approx(0.2 / 2.0, rel=1e-12)
    assert angle == pytest.approx(90.0, abs=1e-10)
    # a small deformation at the classic 45 degrees: D12 = eps / (2 + ...)
    eps = 1e-4
    D12, angle = taylor_deformation(_ellipsoid((1.0 + eps, 1.0 - eps, 1.0), _rot_z(45.0)))
    assert D12 == pytest.approx(eps, rel=1e-8)
    assert angle == pytest.approx(45.0, abs=1e-8)


def test_taylor_deformation_uses_the_shear_plane_section_of_a_tilted_ellipsoid():
    # axes (a, b, c) tilted by phi about x: the x-y block has a^2 and b^2 cos^2 + c^2 sin^2
    a, b, c, phi = 1.5, 1.2, 0.6, 35.0
    D12, angle = taylor_deformation(_ellipsoid((a, b, c), _rot_x(phi)))
    Bxy = math.sqrt(b ** 2 * math.cos(math.radians(phi)) ** 2
                    + c ** 2 * math.sin(math.radians(phi)) ** 2)
    assert D12 == pytest.approx((a - Bxy) / (a + Bxy), rel=1e-12)
    assert angle == pytest.approx(0.0, abs=1e-10)


def test_sphere_is_round_and_axes_match_the_radius():
    mesh = icosphere(3, 2.0, center=(1.0, 1.0, 1.0))
    D12, angle = taylor_deformation(mesh)
    assert abs(D12) < 1e-13 and angle == 0.0
    axes = ellipsoid_axes(mesh)
    np.testing.assert_allclose(axes, axes[0], rtol=1e-13)
    # inscribed polyhedron: a bit smaller than the sphere, by the level-3 facet error
    assert 0.985 < axes[0] / 2.0 < 0.999


def test_max_damage():
    assert max_damage(np.array([0.0, 0.3, 0.95, 0.1])) == 0.95
    assert max_damage(np.zeros(4)) == 0.0
    for bad in (np.array([0.1, 1.2]), np.array([-0.1]), np.array([np.nan]), np.zeros((2, 2)),
                np.zeros(0)):
        with pytest.raises(ValueError, match="d must"):
            max_damage(bad)


def test_volume_and_area_drift_of_a_scaled_mesh():
    mesh = icosphere(2, 3.0)
    v0, a0 = mesh.volume, mesh.area
    scaled = mesh.with_nodes(1.01 * mesh.nodes)
    assert volume_drift(scaled, v0) == pytest.approx(1.01 ** 3 - 1.0, rel=1e-12)
    assert area_drift(scaled, a0) == pytest.approx(1.01 ** 2 - 1.0, rel=1e-12)
    assert volume_drift(mesh, v0) == 0.0
    with pytest.raises(ValueError, match="v0"):
        volume_drift(mesh, 0.0)
    with pytest.raises(ValueError, match="a0"):
        area_drift(mesh, -1.0)


def test_sphere_gap_inside_a_capsule():
    R = 4.0
    capsule = icosphere(3, R)
    n = capsule.face_normals
    h = np.einsum("md,md->m", n, capsule.face_centroids)
    x_g = np.array([0.3, 2.0, -0.4])
    gap = sphere_gap(x_g, 1.0, capsule)
    # convex polyhedron, interior centre: distance = min over the face planes
    assert gap == pytest.approx((h - n @ x_g).min() - 1.0, abs=1e-12)
    assert R - np.linalg.norm(x_g) - 1.0 - 0.02 < gap < R - np.linalg.norm(x_g) - 1.0
    with pytest.raises(ValueError, match="radius"):
        sphere_gap(x_g, 0.0, capsule)
