"""Magnetic field protocols, magnetic torque and background flows (docs/model.md sections 4 and 6)."""

import math

import numpy as np
import pytest

from capswim.fields import (
    CustomField,
    NoField,
    NoFlow,
    RotatingField,
    ShearFlow,
    StaticField,
    magnetic_torque,
    step_out_frequency,
)


def test_no_field_is_zero():
    for t in (0.0, 3.5, 1e6):
        np.testing.assert_array_equal(NoField()(t), np.zeros(3))


def test_static_field_defaults_switch_on_and_normalisation():
    field = StaticField(30.0)
    assert field.t_on == 15.0
    np.testing.assert_allclose(field.direction, [math.sqrt(3.0) / 2.0, 0.5, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(field(0.0), np.zeros(3))
    np.testing.assert_array_equal(field(14.999), np.zeros(3))
    np.testing.assert_allclose(field(15.0), 30.0 * np.array([math.sqrt(3.0) / 2.0, 0.5, 0.0]),
                               rtol=1e-15)
    np.testing.assert_allclose(field(100.0), field(15.0), rtol=0)
    # an unnormalised direction is normalised: |B| = A_m
    other = StaticField(2.0, direction=(0.0, 3.0, 4.0), t_on=-1.0)
    np.testing.assert_allclose(other(0.0), [0.0, 1.2, 1.6], rtol=1e-15)
    assert other.direction == pytest.approx((0.0, 0.6, 0.8), rel=1e-15)


def test_static_field_returns_a_fresh_array():
    field = StaticField(1.0, t_on=0.0)
    b = field(1.0)
    b[:] = 0.0
    assert np.linalg.norm(field(1.0)) == pytest.approx(1.0, rel=1e-15)


def test_rotating_field_values_and_sense_of_rotation():
    A, omega = 40.0, 2.5
    field = RotatingField(A, omega)
    np.testing.assert_allclose(field(0.0), [A, 0.0, 0.0], atol=1e-14)
    np.testing.assert_allclose(field(0.5 * math.pi / omega), [0.0, -A, 0.0], atol=1e-12)
    np.testing.assert_allclose(field(math.pi / omega), [-A, 0.0, 0.0], atol=1e-12)
    t = np.linspace(0.0, 7.0, 50)
    norms = [np.linalg.norm(field(s)) for s in t]
    np.testing.assert_allclose(norms, A, rtol=1e-14)
    # angular velocity (B x dB/dt) / |B|^2 = -omega e_z: clockwise seen from +z
    dt = 1e-6
    for s in (0.3, 1.7, 4.0):
        dB = (field(s + dt) - field(s - dt)) / (2.0 * dt)
        w = np.cross(field(s), dB) / A ** 2
        np.testing.assert_allclose(w, [0.0, 0.0, -omega], atol=1e-7)


def test_rotating_field_switch_on_keeps_the_absolute_phase():
    field = RotatingField(1.0, 0.4, t_on=5.0)
    np.testing.assert_array_equal(field(4.99), np.zeros(3))
    np.testing.assert_allclose(field(5.0), [math.cos(2.0), -math.sin(2.0), 0.0], rtol=1e-15)


def test_custom_field_wraps_and_validates():
    field = CustomField(lambda t: (t, 2.0 * t, -1.0))
    np.testing.assert_allclose(field(1.5), [1.5, 3.0, -1.0], rtol=0)
    with pytest.raises(ValueError, match="shape"):
        CustomField(lambda t: [1.0, 2.0])(0.0)
    with pytest.raises(ValueError, match="non-finite"):
        CustomField(lambda t: [1.0, np.nan, 0.0])(0.0)
    with pytest.raises(ValueError, match="3 real numbers"):
        CustomField(lambda t: ["a", "b", "c"])(0.0)
    with pytest.raises(ValueError, match="callable"):
        CustomField(3.0)


def test_field_arguments_are_checked():
    with pytest.raises(ValueError, match="amplitude"):
        StaticField(-1.0)
    with pytest.raises(ValueError, match="direction"):
        StaticField(1.0, direction=(0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="direction"):
        StaticField(1.0, direction=(1.0, 0.0))
    with pytest.raises(ValueError, match="t_on"):
        StaticField(1.0, t_on=np.nan)
    with pytest.raises(ValueError, match="omega"):
        RotatingField(1.0, np.inf)
    with pytest.raises(ValueError, match="t"):
        RotatingField(1.0, 1.0)(np.nan)


def test_magnetic_torque_direction_and_magnitude():
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = rng.normal(size=3)
        e /= np.linalg.norm(e)
        B = rng.normal(size=3) * 30.0
        T = magnetic_torque(e, B)
        angle = math.acos(np.clip(np.dot(e, B) / np.linalg.norm(B), -1.0, 1.0))
        assert np.linalg.norm(T) == pytest.approx(np.linalg.norm(B) * math.sin(angle), rel=1e-12)
        assert abs(np.dot(T, e)) < 1e-12 * np.linalg.norm(B)
        assert abs(np.dot(T, B)) < 1e-12 * np.linalg.norm(B) ** 2
        # de/dt = Omega x e with Omega along T turns e towards B
        assert np.dot(np.cross(T, e), B) > 0.0
    # aligned: no torque; e = x, B = y: torque +z
    np.testing.assert_array_equal(magnetic_torque([1.0, 0, 0], [5.0, 0, 0]), np.zeros(3))
    np.testing.assert_allclose(magnetic_torque([1.0, 0, 0], [0.0, 2.0, 0]), [0.0, 0.0, 2.0])


def test_step_out_frequency():
    assert step_out_frequency(40.0) == pytest.approx(40.0 / (8.0 * math.pi), rel=1e-15)
    assert step_out_frequency(40.0, radius=2.0, mu=3.0) == pytest.approx(
        40.0 / (8.0 * math.pi * 3.0 * 8.0), rel=1e-15)
    with pytest.raises(ValueError, match="radius"):
        step_out_frequency(1.0, radius=0.0)


def test_background_flows():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(10, 3))
    np.testing.assert_array_equal(NoFlow()(x), np.zeros((10, 3)))
    u = ShearFlow(0.7)(x)
    np.testing.assert_allclose(u[:, 0], 0.7 * x[:, 1], rtol=1e-15)
    np.testing.assert_array_equal(u[:, 1:], 0.0)
    # linear flow: u = G x with G the velocity gradient
    flow = ShearFlow(-1.3)
    np.testing.assert_allclose(flow(x), x @ flow.velocity_gradient.T, rtol=1e-15)
    # vorticity of u = rate (y, 0, 0) is -rate e_z
    G = flow.velocity_gradient
    vort = np.array([G[2, 1] - G[1, 2], G[0, 2] - G[2, 0], G[1, 0] - G[0, 1]])
    np.testing.assert_allclose(vort, [0.0, 0.0, 1.3])
    with pytest.raises(ValueError, match="x"):
        ShearFlow(1.0)(np.zeros(3))
    with pytest.raises(ValueError, match="rate"):
        ShearFlow(np.nan)
