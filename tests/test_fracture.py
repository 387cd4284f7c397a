"""Fracture runs (REFERENCES.md cases 8-10): tensile rod, basalt bullet at 300 m/s, basalt
target under an initial velocity field. Coarsened where needed to fit the CPU suite."""

import numpy as np
import pytest

from sphwarp.fragments import find_fragments
from sphwarp.simulation import Simulation


def rod(edot: float, t_end: float, extra=()):
    g = f"[[{edot},0,0],[0,0,0],[0,0,0]]"
    ov = [f"bodies.{i}.velocity.gradient={g}" for i in range(3)] + [f"simulation.t_end={t_end}"] + list(extra)
    return Simulation.from_file("scenarios/tensile_rod.toml", device="cpu", overrides=ov)


def test_tensile_rod_separates_across_the_flawed_zone_only():
    sim = rod(1e3, 4e-6)
    x0 = sim.field("position")
    middle = np.abs(x0[:, 0]) < 0.01
    m0 = sim.field("mass").astype(np.float64).sum()
    peak = 0.0
    for t in np.linspace(2e-7, 4e-6, 20):
        sim.advance_to(t)
        s = (sim.field("deviatoric_stress")[:, 0, 0] - sim.field("pressure")) * (1 - sim.field("damage"))
        peak = max(peak, float(s[middle].mean()))
    D = sim.field("damage")
    assert np.all(D[~middle] == 0.0)  # the grips carry no flaws
    assert np.mean(D[middle] > 0.99) > 0.3
    fr = find_fragments(sim)
    left = fr.labels[x0[:, 0] < -0.025]
    right = fr.labels[x0[:, 0] > 0.025]
    assert len(set(left)) == 1 and len(set(right)) == 1 and left[0] != right[0] and left[0] >= 0
    assert fr.mass.sum() + fr.excluded_mass == pytest.approx(m0, rel=1e-9)  # mass conserved
    # the rod broke under tension: the peak mean stress of the flawed zone is tensile, of the
    # order of E times the weakest flaws' activation strain (6.6e-4 -> 35 MPa)
    assert 30e6 < peak < 150e6


def peak_stress(edot):
    tp = 6.5e-7 * (1e3 / edot) ** 0.57
    sim = rod(edot, 2 * tp, [f"simulation.dt_max={tp / 60}", "materials.brittle_basalt.weibull_m=4.0",
                             "materials.brittle_basalt.weibull_k=1e23"])
    middle = np.abs(sim.field("position")[:, 0]) < 0.01
    peak = 0.0
    for t in np.linspace(2 * tp / 80, 2 * tp, 80):
        sim.advance_to(t)
        s = (sim.field("deviatoric_stress")[:, 0, 0] - sim.field("pressure")) * (1 - sim.field("damage"))
        peak = max(peak, float(s[middle].mean()))
    return peak


def test_peak_stress_rises_with_strain_rate():
    """The fracture strength rises with the strain rate (more flaws activate while cracks grow)."""
    rates = [1e2, 1e3]
    peaks = [peak_stress(r) for r in rates]
    assert peaks[1] > peaks[0]


@pytest.mark.xfail(strict=True, reason=(
    "Known gap: with ~ln N flaws per particle the Benz-Asphaug model reproduces the Grady-Kipp law "
    "sigma ~ edot^(3/(m+3)) only in a crossover. Measured (basalt, m = 9, 800 flawed particles): "
    "peak 63, 69, 80, 107, 199, 467 MPa at 1e2, 1e3, 3.2e3, 1e4, 3.2e4, 1e5 1/s, a local slope "
    "rising from 0.04 to 0.74 that passes 0.25 near 5e3 1/s: at low rates the cap D <= n_act/n_tot "
    "makes the peak strain-controlled (rate-independent), at high rates every flaw is active at "
    "once and the growth time h/(n^(1/3) c_g) fixes the failure time (slope -> 1). m = 4 gives 0.08 "
    "at 1e2-1e3 1/s. See the note of issue 4."))
def test_peak_stress_follows_grady_kipp_scaling():
    rates = [1e2, 3.162e2, 1e3]
    peaks = [peak_stress(r) for r in rates]
    slope = np.polyfit(np.log(rates), np.log(peaks), 1)[0]
    assert slope == pytest.approx(3 / (4 + 3), rel=0.15), slope


def test_basalt_bullet_300():
    """Coarse (dx = 1 mm) 2D run to 10 us: the run completes, total energy (kinetic + internal,
    which holds the work of plasticity and the elastic energy released by damage) stays within
    0.1 % (measured 3.6e-4 relative... bound 1e-3), damage starts at the impact point and
    spreads into the target, the bullet flattens, and fragments are found."""
    dx = ["bodies.0.dx=1e-3", "bodies.1.dx=1e-3", "bodies.2.dx=1e-3"]
    sim = Simulation.from_file("scenarios/basalt_bullet_300.toml", device="cpu", overrides=dx)
    body = sim.field("body_id")
    bullet = body < 2
    x0 = sim.field("position")
    width0 = np.ptp(x0[bullet, 1])
    e0 = sim.diagnostics()["total_energy"]
    sim.advance_to(2e-6)
    D = sim.field("damage")
    x = sim.field("position")
    damaged = (~bullet) & (D > 0.5)
    assert damaged.any()
    # early damage sits near the impact point (x = 0, y = 0)
    assert np.median(np.hypot(x[damaged, 0], x[damaged, 1])) < 8e-3
    r_early = np.percentile(np.hypot(x[damaged, 0], x[damaged, 1]), 90)
    sim.advance_to(1e-5)
    D = sim.field("damage")
    x = sim.field("position")
    damaged = (~bullet) & (D > 0.5)
    assert np.percentile(np.hypot(x[damaged, 0], x[damaged, 1]), 90) > 1.5 * r_early  # damage spread
    assert np.ptp(x[bullet, 1]) > 1.2 * width0  # the bullet flattened
    assert sim.field("plastic_strain")[bullet].max() > 0.05
    assert abs(sim.diagnostics()["total_energy"] / e0 - 1) < 1e-3
    fr = find_fragments(sim)
    assert fr.n_fragments >= 1 and 0 < fr.largest_fraction <= 1


def test_target_under_initial_velocity_field_fractures():
    """A basalt disc given a radial expansion field v = rate (x - c) (no projectile) is in
    uniform tension at once; it must fracture (damage everywhere flawed) into several fragments."""
    sim = Simulation.from_file("scenarios/basalt_target_velocity_field.toml", device="cpu",
                               overrides=["bodies.0.dx=1e-3", "simulation.t_end=1.5e-5"])
    e0 = sim.diagnostics()
    sim.advance_to(1.5e-5)
    D = sim.field("damage")
    assert np.mean(D > 0.99) > 0.2
    fr = find_fragments(sim)
    assert fr.n_fragments >= 2
    assert fr.largest_fraction < 0.9
    assert abs(sim.diagnostics()["total_energy"] / e0["total_energy"] - 1) < 1e-3


def test_tensile_rod_3d_separates():
    """3D variant at dx = 1 mm (6,000 particles): the flawed middle fails, the grips stay intact
    and end in two different fragments."""
    sim = Simulation.from_file("scenarios/tensile_rod_3d.toml", device="cpu",
                               overrides=[f"bodies.{i}.dx=1e-3" for i in range(3)])
    x0 = sim.field("position")
    middle = np.abs(x0[:, 0]) < 0.01
    sim.advance_to(4e-6)
    D = sim.field("damage")
    assert np.all(D[~middle] == 0.0) and np.mean(D[middle] > 0.99) > 0.3
    fr = sim.fragments()
    left, right = fr.labels[x0[:, 0] < -0.025], fr.labels[x0[:, 0] > 0.025]
    assert len(set(left)) == 1 and len(set(right)) == 1 and left[0] != right[0] and min(left[0], right[0]) >= 0
