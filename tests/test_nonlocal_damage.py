"""Nonlocal damage: material key ``nonlocal_radius`` (kernels/physics/damage.py ``build_nonlocal``).

A particle in tension is damaged by the weighted averages, over its material's intact brittle
particles within R, of the local tensile strain and of the probabilistic flaws' counts at that
strain (Pijaudier-Cabot & Bazant 1987; Bazant & Jirasek 2002's bell weight). Checked here: in a
uniform strain the mean count is the Weibull law's k V eps^m of a particle's volume at two spacings
(the probabilistic flaws' mean count; Weibull 1939), a radius below the spacing gives the local
model bit for bit, and a decomposed run refuses the key. The kernel against its NumPy rule in 1-3D,
float32 and float64: tests/test_kernels_bruteforce.py ``test_nonlocal_damage``. How it changes
the fragmentation's dependence on the spacing: docs/verification.md ("The expanding disc across
resolutions").
"""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from sphwarp.kernels.device.types import real_types
from sphwarp.kernels.physics import damage as damage_kernels
from sphwarp.setup import flaws
from sphwarp.setup.materials import library_material, material_params
from sphwarp.stepping.neighbors import NeighborGrid

M, K_W = 9.0, 4e35  # basalt's Weibull exponent and coefficient (1/m^3)
ROD = Path(__file__).resolve().parents[1] / "scenarios" / "tensile_rod.toml"


def lattice_counts(dx: float, radius: float, count: float, precision: str, device: str, seed: int):
    """A cube 24 mm wide of particles at spacing ``dx`` (m), probabilistic flaws of basalt's Weibull law,
    all in the uniform tensile strain eps at which a particle's mean count k V eps^m is ``count``,
    through the nonlocal kernel with R = ``radius``: (the active counts of the particles farther
    than R from the cube's faces, the seeded counts n_j(eps) of the same particles)."""
    T = real_types(precision)
    side = round(24e-3 / dx)
    axis = (np.arange(side) - 0.5 * (side - 1)) * dx
    x = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    n = len(x)
    volume = dx ** 3
    rng = np.random.default_rng(seed)
    f = flaws.seed_probabilistic(n, n * volume, K_W, M, rng)
    eps = (count / (K_W * volume)) ** (1.0 / M)
    eps_min, xx = f.thresholds[0::2], f.thresholds[1::2]
    seeded = np.where(eps >= eps_min, 1.0 + xx * ((eps / eps_min) ** M - 1.0), 0.0)
    mat = dataclasses.replace(library_material("basalt"), flaw_model="probabilistic", crack_front=0.0,
                              nonlocal_radius=radius)
    arr = lambda a, t=T.Real: wp.array(np.asarray(a).astype(T.np_dtype), dtype=t, device=device)  # noqa: E731
    g = NeighborGrid(3, 2.6 * dx, 64, n, precision, device, list_capacity=0)
    xs = arr(x, T.vec3)
    g.build(xs)
    active, rate, dt = arr(np.zeros(n)), arr(np.zeros(n)), arr([1e30])
    wp.launch(damage_kernels.build_nonlocal(precision).nonlocal_damage, dim=n,
              inputs=[g.cells, xs, arr(np.full(n, 1.3 * dx)), arr(np.full(n, mat.rho0 * volume)),
                      arr(np.full(n, mat.rho0)), arr(np.full(n, eps)), arr(np.zeros(n)),
                      wp.array(f.offsets.astype(np.int32), dtype=wp.int32, device=device), arr(f.thresholds),
                      wp.zeros(n, dtype=wp.int32, device=device),
                      wp.array([material_params(mat, precision)], dtype=T.MaterialParams, device=device),
                      T.Real(0.0), n],
              outputs=[active, rate, dt], device=device)
    inner = np.all(np.abs(x) < axis.max() - radius, axis=1)
    return active.numpy()[inner].astype(np.float64), seeded[inner]


@pytest.mark.parametrize("count", [0.2, 3.0], ids=["below-one", "above-one"])
def test_mean_count_in_a_uniform_strain_is_the_weibull_count(precision, device, count):
    """In a uniform tensile strain every particle's nonlocal strain is that strain, and its count,
    the weighted mean of its neighbours' probabilistic counts, has the mean k V eps^m of the
    Weibull law (the probabilistic flaws' count has that mean: docs/physics.md), at 1 mm and at
    0.5 mm with the same R = 2.5 mm: the mean over the particles farther than R from the faces
    (the two spacings' particle volumes differ 8 times, eps is set per spacing for the same
    k V eps^m) lies within 4 standard errors of it, the standard error that of the mean of the
    same particles' own counts (4 standard errors are 0.6 to 11 % of the law's count here; the exact
    rule is pinned by the brute-force test); and the averages scatter less than the particles' own
    counts do."""
    for dx in (1e-3, 5e-4):
        nonlocal_counts, own = lattice_counts(dx, 2.5e-3, count, precision, device, seed=3)
        stderr = own.std() / np.sqrt(own.size)
        assert abs(nonlocal_counts.mean() - count) < 4.0 * stderr, (dx, nonlocal_counts.mean(), count, stderr)
        assert nonlocal_counts.std() < own.std()  # averaged over about 60 to 500 neighbours


def test_radius_below_the_spacing_is_the_local_model():
    """R below the spacing leaves each particle alone in its average: the tensile rod (2D, float32)
    with probabilistic flaws and no crack front gives the same damage, bit for bit, with
    nonlocal_radius = 0.1 mm (dx = 0.5 mm) as with the local model, and a different one with
    R = 2 mm (the crack's band widens: more particles fully damaged)."""
    from sphwarp.simulation import Simulation

    base = ['materials.brittle_basalt.flaw_model="probabilistic"', "materials.brittle_basalt.crack_front=0"]
    runs = {}
    for radius in (0.0, 1e-4, 2e-3):
        sim = Simulation.from_file(ROD, device="cpu",
                                   overrides=base + [f"materials.brittle_basalt.nonlocal_radius={radius}"])
        sim.advance_to(4e-6)
        runs[radius] = sim.field("damage")
    assert np.count_nonzero(runs[0.0] >= 1.0) > 100
    np.testing.assert_array_equal(runs[1e-4], runs[0.0])
    assert np.count_nonzero(runs[2e-3] >= 1.0) > np.count_nonzero(runs[0.0] >= 1.0)


def test_a_decomposed_run_refuses_the_nonlocal_radius(tmp_path):
    """The ranks' halo layers do not hold the neighbours within R, nor do ghosts carry flaws: a
    decomposed run of a scenario with a nonlocal radius stops before any work, naming the key."""
    from sphwarp.parallel.start import refuse_single_device_models
    from sphwarp.setup.scenario import ScenarioError, load_scenario

    scenario = load_scenario(ROD, ['materials.brittle_basalt.flaw_model="probabilistic"',
                                                             "materials.brittle_basalt.nonlocal_radius=1e-3"])
    with pytest.raises(ScenarioError, match="materials.brittle_basalt.nonlocal_radius"):
        refuse_single_device_models(scenario)
    refuse_single_device_models(load_scenario(ROD))  # (local: runs)
