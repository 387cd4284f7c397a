"""Checks of the exact reference solutions in tests/exact.py against published values and conservation."""

import math

import numpy as np
import pytest

from exact import hugoniot_elastic_limit, planar_impact_hugoniot, riemann_star_state, sod_exact


def test_sod_star_state_matches_toro():
    st = riemann_star_state()
    assert st["p_star"] == pytest.approx(0.30313, abs=1e-4)
    assert st["u_star"] == pytest.approx(0.92745, abs=1e-4)
    assert st["rho_star_L"] == pytest.approx(0.42632, abs=1e-4)
    assert st["rho_star_R"] == pytest.approx(0.26557, abs=1e-4)
    assert st["shock_R"] == pytest.approx(1.75216, abs=1e-4)


@pytest.mark.parametrize("left, right, p_star, u_star, rho_l, rho_r", [
    ((1.0, -2.0, 0.4), (1.0, 2.0, 0.4), 0.00189, 0.0, 0.02185, 0.02185),  # Toro test 2
    ((1.0, 0.0, 1000.0), (1.0, 0.0, 0.01), 460.894, 19.5975, 0.57506, 5.99924),  # Toro test 3
    ((5.99924, 19.5975, 460.894), (5.99242, -6.19633, 46.0950), 1691.64, 8.68975, 14.2823, 31.0426),
])
def test_other_toro_problems(left, right, p_star, u_star, rho_l, rho_r):
    st = riemann_star_state(left, right)
    for key, ref in (("p_star", p_star), ("u_star", u_star), ("rho_star_L", rho_l), ("rho_star_R", rho_r)):
        assert st[key] == pytest.approx(ref, rel=1e-4, abs=1e-5)


def test_sod_profile_at_t02():
    t, x = 0.2, np.linspace(0.0, 1.0, 200_001)
    rho, u, p, e = sod_exact(x, t)
    st = riemann_star_state()
    # Undisturbed states beyond the head of the rarefaction and the shock.
    assert np.all(rho[x < 0.5 - 1.1833 * t] == 1.0) and np.all(p[x > 0.5 + 1.7522 * t] == 0.1)
    # Shock position from the profile: last point where the density differs from rho_R.
    x_shock = x[np.nonzero(rho != 0.125)[0][-1]]
    assert (x_shock - 0.5) / t == pytest.approx(1.75216, abs=1e-4)
    # Contact: pressure and velocity continuous, density jumps from rho*_L to rho*_R.
    mid = (x > 0.5 + 0.5 * t) & (x < 0.5 + 1.7 * t)
    assert np.allclose(p[mid], st["p_star"]) and np.allclose(u[mid], st["u_star"])
    assert set(np.round(rho[mid], 5)) == {0.42632, 0.26557}
    assert np.allclose(e, p / (0.4 * rho))
    # Continuous across the rarefaction fan (no jumps larger than a grid step allows).
    fan = x < 0.5 + st["u_star"] * t - 1e-3
    assert np.max(np.abs(np.diff(rho[fan]))) < 1e-4


def test_sod_rankine_hugoniot_across_shock():
    t, gamma = 0.2, 1.4
    s = riemann_star_state()["shock_R"]
    xs = 0.5 + s * t
    rho, u, p, e = sod_exact(np.array([xs - 1e-6, xs + 1e-6]), t)
    mass = rho * (u - s)
    momentum = mass * u + p
    energy = mass * (e + 0.5 * u**2) + p * u
    for flux in (mass, momentum, energy):
        assert flux[0] == pytest.approx(flux[1], rel=1e-10)
    assert rho[1] == 0.125 and rho[0] == pytest.approx(0.26557, abs=1e-4)


def test_sod_t0_and_symmetry():
    x = np.linspace(0.0, 1.0, 101)
    rho, u, p, _ = sod_exact(x, 0.0)
    assert np.all(rho[x < 0.5] == 1.0) and np.all(rho[x > 0.5] == 0.125) and np.all(u == 0.0)
    # Mirror problem: swapping the states and reversing velocities mirrors the solution.
    a = sod_exact(x, 0.1, left=(1.0, 0.5, 2.0), right=(0.3, -0.2, 0.4))
    b = sod_exact(1.0 - x, 0.1, left=(0.3, 0.2, 0.4), right=(1.0, -0.5, 2.0))
    assert np.allclose(a[0][1:-1], b[0][1:-1]) and np.allclose(a[1], -b[1])


def test_identical_plates():
    rho0, c0, s, v = 2785.0, 5328.0, 1.338, 800.0
    h = planar_impact_hugoniot(rho0, c0, s, rho0, c0, s, v)
    assert h["u_p"] == pytest.approx(v / 2, rel=1e-12)
    assert h["P"] == pytest.approx(rho0 * (c0 + s * v / 2) * v / 2, rel=1e-12)
    assert h["U_a"] == pytest.approx(h["U_b"]) and h["U_a_lab"] == pytest.approx(v - h["U_b"])
    us = c0 + s * v / 2
    assert h["rho1_a"] == pytest.approx(rho0 * us / (us - v / 2)) == h["rho1_b"]


@pytest.mark.parametrize("flyer, target", [
    ((8930.0, 3940.0, 1.49), (2785.0, 5328.0, 1.338)),  # copper on aluminium: A > 0 branch
    ((2785.0, 5328.0, 1.338), (8930.0, 3940.0, 1.49)),  # aluminium on copper
    ((1180.0, 2600.0, 1.5), (2700.0, 2600.0, 1.62)),  # nylon-like on basalt
])
def test_dissimilar_plates_pressure_equality(flyer, target):
    (ra, ca, sa), (rb, cb, sb), v = flyer, target, 1500.0
    h = planar_impact_hugoniot(ra, ca, sa, rb, cb, sb, v)
    up = h["u_p"]
    assert 0.0 < up < v
    p_a = ra * (ca + sa * (v - up)) * (v - up)
    p_b = rb * (cb + sb * up) * up
    assert p_a == pytest.approx(p_b, rel=1e-12) and h["P"] == pytest.approx(p_b, rel=1e-12)
    # Mass conservation across each shock: rho0 U = rho1 (U - u).
    assert h["rho1_b"] * (h["U_b"] - up) == pytest.approx(rb * h["U_b"])
    assert h["rho1_a"] * (h["U_a"] - (v - up)) == pytest.approx(ra * h["U_a"])
    # The denser, stiffer flyer drives the interface faster than v/2.
    assert (up > v / 2) == (ra * ca > rb * cb)


def test_hugoniot_elastic_limit():
    Y0, K, G = 3.5e9, 26.7e9, 22.7e9  # basalt
    nu = (3 * K - 2 * G) / (2 * (3 * K + G))
    assert hugoniot_elastic_limit(Y0, K, G) == pytest.approx(Y0 * (1 - nu) / (1 - 2 * nu), rel=1e-12)
    assert hugoniot_elastic_limit(1.0, 1.0, 1.5) == pytest.approx((1.0 + 2.0) / 3.0)
    assert math.isclose(hugoniot_elastic_limit(Y0, K, G), Y0 * (K + 4 * G / 3) / (2 * G))
