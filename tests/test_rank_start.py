"""A decomposed run's start without the whole run on a rank (sphwarp/parallel/start.py), without MPI:
each rank's block of the lattice, its constraints and its flaws, made in bounded chunks
(sphwarp/setup/build.py ``layout``, ``block_particles``; sphwarp/setup/flaws.py ``keep``), are the
one-device build's to the bit, and the host memory of the start follows the block, not the run."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from sphwarp.parallel.start import block
from sphwarp.setup import build
from sphwarp.setup import flaws as flaw_seeding
from sphwarp.setup.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]

#: Every shape kind and lattice: (scenario, overrides).
SHAPES = {
    "segments-1d": ("sod_shock_tube.toml", []),
    "rectangles-linear-velocity-regions": ("tensile_rod.toml", ["bodies.0.dx=1e-3", "bodies.1.dx=1e-3",
                                                                "bodies.2.dx=1e-3"]),
    "circle-hexagonal-radial-velocity": ("basalt_target_velocity_field.toml", ['bodies.0.lattice="hexagonal"',
                                                                               "bodies.0.dx=1e-3"]),
    "rings-2d": ("colliding_rings.toml", ["bodies.0.dx=2e-3", "bodies.1.dx=2e-3"]),
    "cylinder-and-box": ("basalt_bullet_300_3d.toml", ["bodies.0.dx=2e-3", "bodies.1.dx=4e-3"]),
    "spheres-hexagonal": ("nakamura_fujiwara.toml", ['bodies.0.lattice="hexagonal"', "bodies.0.dx=5e-3",
                                                     "bodies.1.dx=2e-3"]),
    "rings-cylinder-3d": ("taylor_bar.toml", []),
    "mesh-and-box": ("mesh_bullet.toml", ["bodies.0.dx=2e-3", "bodies.1.dx=2e-3"]),
}


def _scenario(name: str):
    file, overrides = SHAPES[name]
    return load_scenario(ROOT / "scenarios" / file, overrides)


@pytest.mark.parametrize("name", list(SHAPES))
def test_every_block_of_the_chunked_lattice_is_the_whole_builds(name):
    """build.py ``layout`` (a sixteenth of the run's particles a chunk here, so that the bodies
    are cut into many) and ``block_particles`` of the 3 blocks of 3 ranks and of blocks that cut the
    bodies anywhere: every column, the velocity constraints, the box and h_max are the
    one-device build's, bit for bit."""
    scenario = _scenario(name)
    data, _, _ = build.particles(scenario)
    mask, prescribed, _ = build.boundaries(scenario, data)
    n = len(data["m"])
    lay = build.layout(scenario, chunk=max(n // 16, 1))
    assert lay.n == n and lay.counts == np.bincount(data["body"]).tolist()
    assert len(lay.chunks) >= len(scenario.bodies) + 6  # (cut into many)
    assert lay.extent == tuple(float(e) for e in np.ptp(data["x"], axis=0))
    assert lay.h_max == float(data["h"].max())
    rng = np.random.default_rng(0)
    for lo, hi in [block(n, r, 3) for r in range(3)] + [tuple(sorted(rng.integers(0, n + 1, 2))) for _ in range(3)]:
        got = build.block_particles(scenario, (lo, hi), lay)
        for key, column in data.items():
            assert got[key].dtype == column.dtype and np.array_equal(got[key], column[lo:hi]), (key, lo, hi)
        got_mask, got_prescribed, _ = build.boundaries(scenario, got, check=False)
        assert np.array_equal(got_mask, mask[lo:hi]) and np.array_equal(got_prescribed, prescribed[lo:hi])


@pytest.mark.parametrize("flaws", [[], ["materials.brittle_basalt.flaw_factor=2"],
                                   ['materials.brittle_basalt.flaw_model="probabilistic"']],
                         ids=["explicit", "explicit-factor-2", "probabilistic"])
def test_the_flaws_drawn_in_chunks_are_the_whole_draws(flaws):
    """build.py ``seed_flaws`` with ``keep``, its draws made 37 at a time (so that a batch of the
    explicit dealing spans hundreds of calls): each block's flaws, put together, are the
    one-device draw's offsets and thresholds, bit for bit, at 1, 3 and 4 ranks and for blocks
    that start or end inside the brittle body."""
    scenario = load_scenario(ROOT / "scenarios" / "tensile_rod.toml",
                             ["bodies.0.dx=1e-3", "bodies.1.dx=1e-3", "bodies.2.dx=1e-3", *flaws])
    data, _, _ = build.particles(scenario)
    counts = np.bincount(data["body"], minlength=len(scenario.bodies))
    whole = build.seed_flaws(scenario, counts)
    n = int(counts.sum())
    assert whole.thresholds.size >= 2 * counts[1]
    for blocks in ([(0, n)], [block(n, r, 3) for r in range(3)], [block(n, r, 4) for r in range(4)],
                   [(0, counts[0] + 7), (counts[0] + 7, n - counts[2] - 5), (n - counts[2] - 5, n)]):
        parts = [build.seed_flaws(scenario, counts, keep, chunk=37) for keep in blocks]
        got = flaw_seeding.concatenate(parts)
        assert np.array_equal(got.offsets, whole.offsets) and np.array_equal(got.thresholds, whole.thresholds)


@pytest.mark.parametrize("n,factor", [(1, 1.0), (2, 1.0), (500, 1.0), (500, 3.0), (3000, 1.5)])
def test_a_bodys_kept_flaws_are_its_whole_lists(n, factor):
    """flaws.py ``seed_body`` with ``keep`` against the whole list, chunks of 1 (up to 500
    particles), 63 and 10^6 draws (one call), every particle's flaws and the generator's state
    after them (the next body's draws)."""
    whole_rng = np.random.default_rng(11)
    whole = flaw_seeding.seed_body(n, 1.0e-6, 4.0e35, 9.0, whole_rng, factor=factor)
    for chunk in ((1,) if n <= 500 else ()) + (63, 10**6):
        for lo, hi in [(0, n), (0, n // 2), (n // 3, n), (n // 4, n // 4 + 1)]:
            rng = np.random.default_rng(11)
            got = flaw_seeding.seed_body(n, 1.0e-6, 4.0e35, 9.0, rng, factor=factor, keep=(lo, hi), chunk=chunk)
            assert np.array_equal(got.offsets, whole.offsets[lo:hi + 1] - whole.offsets[lo])
            assert np.array_equal(got.thresholds, whole.thresholds[whole.offsets[lo]:whole.offsets[hi]])
            assert rng.bit_generator.state == whole_rng.bit_generator.state


def _host_peak(run) -> int:
    """The peak of the host memory ``run`` allocates (bytes, tracemalloc: NumPy's arrays included)."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        run()
        return tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()


def test_a_ranks_start_holds_its_share_not_the_run():
    """The host build of the last rank's block of 8 (``layout``, ``block_particles``,
    ``boundaries``, ``seed_flaws`` with ``keep``, in chunks of 2^12 lattice points and draws)
    against the whole build (``particles``, ``boundaries``, ``seed_flaws``) of the tensile rod's
    2D lattice at dx = 0.1 mm, every body brittle (6e4 particles, 7.2e5 flaws): the whole build
    peaks at about 0.38 kB a particle (the lattice's columns, the N ln N draws and their sort),
    a rank at its share (1/8 = 0.125) and the bounded chunks, the cover flags (1 byte a particle)
    and a fixed part: measured 0.10 to 0.12 of the whole's over ranks 0, 3, 7; asserted below
    twice the share."""
    scenario = load_scenario(ROOT / "scenarios" / "tensile_rod.toml",
                             ["bodies.0.dx=1e-4", "bodies.1.dx=1e-4", "bodies.2.dx=1e-4",
                              'bodies.0.material="brittle_basalt"', 'bodies.2.material="brittle_basalt"'])

    def whole():
        data, _, _ = build.particles(scenario)
        build.boundaries(scenario, data)
        build.seed_flaws(scenario, np.bincount(data["body"]))

    def own():
        lay = build.layout(scenario, chunk=1 << 12)
        keep = block(lay.n, 7, 8)
        data = build.block_particles(scenario, keep, lay)
        build.boundaries(scenario, data, check=False)
        build.seed_flaws(scenario, lay.counts, keep, chunk=1 << 12)

    peak_whole, peak_own = _host_peak(whole), _host_peak(own)
    assert peak_whole > 300 * 6.0e4, peak_whole  # (the whole build measured as such)
    assert peak_own < 2 * peak_whole / 8, (peak_own, peak_whole)
