"""A run decomposed over MPI ranks (sphwarp/parallel/): the bisection (serial and collective),
the ghost selection (always), and, where mpiexec and mpi4py are installed (the optional ``mpi``
extra), runs over 2, 3 and 4 ranks (oversubscribed on a 2-core machine) against the one-rank run,
the bit-identical resume on the same number of ranks and the resume on another, a failing rank
and a watchdog stop.

The smooth problem is the colliding rubber rings (scenarios/colliding_rings.toml: strength,
artificial stress, XSPH) coarsened to dx = 2 mm, 1096 particles, in float64, to t = 20 us (167
steps). A decomposed step is the one-rank step with the pair sums of the particles next to a
subdomain edge added in another order, so the runs agree to round-off grown over the steps: the
test allows 1e-10 relative (what issue 33 asks; measured: 5e-15 on 2 and 4 ranks). Momentum is
conserved to round-off: the total stays below 1e-14 of one ring's momentum (0.52 kg m/s per m)."""

import csv
import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from sphwarp.parallel.comm import SerialComm
from sphwarp.parallel.decompose import bisect, box_distance, locate, parallel_bisect
from sphwarp.parallel.halo import LAYERS, plans
from sphwarp.parallel.start import WholeRun, block, block_rows, host_setup

ROOT = Path(__file__).resolve().parents[1]
RINGS = ROOT / "scenarios" / "colliding_rings.toml"
COARSE = ['simulation.precision="float64"', "bodies.0.dx=2e-3", "bodies.1.dx=2e-3", "simulation.t_end=2e-5",
          "simulation.output_interval=1e-5"]
HAVE_MPI = shutil.which("mpiexec") is not None and importlib.util.find_spec("mpi4py") is not None
needs_mpi = pytest.mark.skipif(not HAVE_MPI, reason="needs mpiexec and mpi4py (pip install 'sphwarp[mpi]')")


def test_bisection_balances_counts_and_is_deterministic():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1001, 3)) * [3.0, 1.0, 0.2]
    for parts in (1, 2, 3, 4, 7):
        labels, boxes = bisect(x, parts)
        counts = np.bincount(labels, minlength=parts)
        assert counts.sum() == 1001 and counts.max() - counts.min() <= 2, counts  # one per cut level
        for r in range(parts):  # each part inside its box
            assert box_distance(x[labels == r], boxes[r]).max() == 0.0
        again, _ = bisect(x.copy(), parts)
        assert np.array_equal(again, labels)
    labels, _ = bisect(x, 2)
    assert np.ptp(x[labels == 0, 0]) < 0.6 * np.ptp(x[:, 0])  # the first cut is across the longest axis


def test_the_collective_bisection_is_the_serial_one():
    """decompose.py ``parallel_bisect`` (reductions only; here over one rank holding the
    particles in a shuffled order) cuts exactly as ``bisect`` of the particles in id order,
    ties in a coordinate included; ``locate`` puts every point in exactly one box, its own
    part's except on a cut."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1001, 3)) * [3.0, 1.0, 0.2]
    x[::7, 0] = 0.5  # ties on the first cut's axis
    shuffle = rng.permutation(1001)
    for parts in (1, 2, 3, 4, 7):
        labels, boxes = bisect(x, parts)
        got, got_boxes = parallel_bisect(SerialComm(), x[shuffle], shuffle, parts)
        assert np.array_equal(got, labels[shuffle]) and np.array_equal(got_boxes, boxes)
        where = locate(x, boxes)
        assert (where >= 0).all()
        off = where != labels
        for i in np.flatnonzero(off):  # on a cut: in both closed boxes
            assert box_distance(x[i:i + 1], boxes[labels[i]])[0] == 0.0 == box_distance(x[i:i + 1], boxes[where[i]])[0]
        assert off.mean() < 0.02


def test_ghosts_cover_the_two_layers_and_the_exchange_lists_match():
    """Every particle within LAYERS * width of a rank's owned particles is a ghost there (brute
    force), and what rank o sends rank r lists, in order, the particles r's ghosts copy."""
    rng = np.random.default_rng(5)
    x = np.zeros((600, 3))
    x[:, :2] = rng.uniform(0.0, 1.0, size=(600, 2))
    width = 0.06
    labels, boxes = bisect(x, 3, dimension=2)
    ranks = plans(x, labels, boxes, width)
    for r, plan in enumerate(ranks):
        owned = x[plan.owned]
        d = np.sqrt(((x[:, None, :] - owned[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        near = np.flatnonzero((d <= LAYERS * width) & (labels != r))
        assert set(near) <= set(plan.ghosts)
        assert np.array_equal(np.sort(np.concatenate([plan.owned, plan.ghosts])), np.unique(plan.slots))
        for o, idx in plan.recv.items():
            sent = ranks[o].owned[ranks[o].send[r]]
            assert np.array_equal(plan.slots[idx], sent)


def test_box_tests_skip_infinite_sides_and_give_the_whole_formulas_bits():
    """decompose.py ``locate`` and ``box_distance`` test only a box's finite sides (a bisection's
    boxes have few); they give exactly the whole formulas' results, for points with coordinates
    that are not finite or overflow too."""
    rng = np.random.default_rng(11)
    x = rng.normal(size=(3000, 3)) * [3.0, 1.0, 0.2]
    y = 1.3 * x + 0.01
    y[::97] = np.nan
    y[5::101, 1] = np.inf
    y[7::103, 2] = -np.inf
    y[11::91] = 1e308
    for parts in (1, 2, 3, 7):
        _, boxes = bisect(x, parts)
        whole = np.full(y.shape[0], -1, dtype=np.int32)
        with np.errstate(invalid="ignore", over="ignore"):  # (the odd points)
            for r in range(parts):
                inside = np.all((y >= boxes[r, 0]) & ((y < boxes[r, 1]) | np.isposinf(boxes[r, 1])), axis=1)
                whole[(whole < 0) & inside] = r
                d = np.maximum(boxes[r, 0] - y, 0.0) + np.maximum(y - boxes[r, 1], 0.0)
                assert np.array_equal(box_distance(y, boxes[r]), np.sqrt((d * d).sum(axis=1)), equal_nan=True)
            assert np.array_equal(locate(y, boxes), whole)


def test_particle_rows_travel_as_bytes_and_come_back_the_same():
    """rows.py ``pack`` / ``unpack`` (a rebuild's migrants and ghosts, one Alltoallv): sets of every
    column with their flaws, an empty set and None, one after the other, come back the same
    (dtypes, shapes, values), every column aligned in the buffer; the one-rank ``alltoallv``."""
    from sphwarp.parallel import rows as particle_rows

    setup = host_setup(load_scenario_coarse(), "cpu", (0, 1))
    rows = block_rows(setup, "float64")
    assert rows["flaw_count"].sum() > 0
    sets = [particle_rows.take(rows, np.arange(5, 12)), None, particle_rows.take(rows, np.arange(0)),
            particle_rows.take(rows, [3, 40, 41], flaws=False)]
    buffer, counts = particle_rows.pack(sets)
    got, got_counts = SerialComm().alltoallv(buffer, counts)
    back = particle_rows.unpack(got, got_counts, rows)
    assert back[1] is None and back[2] is None and counts[2] == 0 and (counts % 8 == 0).all()
    for s, b in ((sets[0], back[0]), (sets[3], back[3])):
        for name in (*particle_rows.names(rows), "flaws"):
            assert b[name].dtype == s[name].dtype and np.array_equal(b[name], s[name]), name
            assert b[name].ctypes.data % min(8, b[name].dtype.itemsize) == 0, name


def load_scenario_coarse():
    from sphwarp.setup.scenario import load_scenario

    return load_scenario(ROOT / "scenarios" / "basalt_bullet_300_3d.toml", ["bodies.0.dx=4e-3", "bodies.1.dx=4e-3"])


@pytest.mark.parametrize("flaws", [[], ["materials.brittle_basalt.flaw_factor=2"],
                                   ['materials.brittle_basalt.flaw_model="probabilistic"']],
                         ids=["explicit", "explicit-factor-2", "probabilistic"])
def test_each_ranks_own_first_particles_are_the_one_device_runs(flaws):
    """start.py: the blocks of particle rows every rank makes from the scenario (4 ranks here),
    put together, are the one-device Simulation's particles: every model column, the flaws
    (explicit: every body's draws made from the seed on every rank, each keeping its block's
    flaws; build.py ``seed_flaws`` ``keep``), the built state fields (those its first evaluation
    does not change) and the global ids; the step configuration is the one-device one."""
    from sphwarp import Simulation
    from sphwarp.parallel.rows import MODEL_ROWS, concat, of_simulation
    from sphwarp.setup.scenario import load_scenario

    scenario = load_scenario(ROOT / "scenarios" / "tensile_rod.toml",
                             ["bodies.0.dx=2e-3", "bodies.1.dx=2e-3", "bodies.2.dx=2e-3", *flaws])
    sim = Simulation(scenario, device="cpu")
    ref = of_simulation(sim)
    shares = [host_setup(sim.scenario, "cpu", (r, 4)) for r in range(4)]
    assert all(setup.config == sim.config and setup.h_max == sim.initial_h_max for setup in shares)
    assert [setup.keep for setup in shares] == [block(sim.n_particles, r, 4) for r in range(4)]
    got = concat([block_rows(setup, sim.precision) for setup in shares])
    brittle = ref["has_flaws"].astype(bool)  # the middle body's 50 of 150: the blocks of 37, 38 cut into it
    assert brittle.sum() == 50 and ref["flaws"].size >= 2 * brittle.sum()  # explicit: several a particle
    for name in ("gid", *MODEL_ROWS, "flaw_count", "flaws", "has_flaws", "position", "velocity", "internal_energy",
                 "distension", "damage"):
        assert got[name].dtype == ref[name].dtype and np.array_equal(got[name], ref[name]), name


def _mpi(args, ranks=None, timeout=300):
    cmd = [sys.executable, "-m", "sphwarp", *args] if ranks is None else ["mpiexec", "-n", str(ranks), sys.executable,
                                                                         *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)


def _run(out: Path, ranks: int | None, extra=()):
    args = ["run", str(RINGS), "--out", str(out), "--no-progress", "--device", "cpu",
            *[a for o in [*COARSE, *extra] for a in ("--set", o)]]
    if ranks is not None:
        args += ["--ranks", str(ranks)]
    return _mpi(args)


def _snapshots(folder: Path) -> dict[str, np.ndarray]:
    out = {}
    with h5py.File(folder / "particles.vtkhdf") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.dtype.kind == "f":
                out[name] = obj[()]
        f.visititems(visit)
    return out


def _diagnostics(folder: Path) -> list[dict]:
    with open(folder / "diagnostics.csv") as f:
        return list(csv.DictReader(line for line in f if not line.startswith("#")))


def _baseline(folder: Path) -> dict:
    """The watchdog's baseline a run's checkpoint records (first dt, domain box, neighbour count)."""
    with h5py.File(folder / "checkpoint.h5") as f:
        return json.loads(f["run"].asstr()[()])["watchdog"]


@pytest.fixture(scope="module")
def rings(tmp_path_factory):
    """The rings on 1, 2 and 4 ranks (one run each, shared by the tests): folder by rank count."""
    base = tmp_path_factory.mktemp("rings")
    out = {}
    for n in (None, 2, 4):
        run = _run(base / f"n{n}", n)
        assert run.returncode == 0, run.stderr
        if n:
            assert f"decomposed over {n} MPI ranks" in run.stderr
            assert "rebuilds (migration, ghosts)" in run.stderr
        out[n] = base / f"n{n}"
    return out


@needs_mpi
def test_two_and_four_ranks_agree_with_one_and_conserve_momentum(rings):
    ref, ref_rows = _snapshots(rings[None]), _diagnostics(rings[None])
    for n in (2, 4):
        got = _snapshots(rings[n])
        assert got.keys() == ref.keys()
        for name, values in ref.items():
            scale = max(np.abs(values).max(), 1e-300)
            assert np.abs(got[name] - values).max() <= 1e-10 * scale, (n, name)
        rows = _diagnostics(rings[n])
        assert [r["step"] for r in rows] == [r["step"] for r in ref_rows]  # rows on the same steps
        assert _baseline(rings[n]) == _baseline(rings[None])  # the ranks' start: the one-device watchdog's
        for r, s in zip(rows, ref_rows):
            for key in ("time", "dt", "mass", "kinetic_energy", "internal_energy", "total_energy"):
                assert abs(float(r[key]) - float(s[key])) <= 1e-10 * abs(float(s[key])), (n, key, r["step"])
            ring = abs(float(s["momentum_x[body:left_ring]"]))
            assert abs(float(r["momentum_x"])) < 1e-14 * ring and abs(float(r["momentum_y"])) < 1e-14 * ring


@needs_mpi
def test_two_ranks_with_the_exchange_overlapped_equal_two_without(rings, tmp_path):
    """The rings on 2 ranks with the halo exchange overlapped (sphwarp/parallel/overlap.py: begin_step
    of the owned rows and the interior rows' velocity gradient before the exchange ends; on CUDA
    by default, here asked for on the CPU) give the 2-rank run without it to the bit, every
    snapshot field and diagnostics row, and so the one-rank run within 1e-10."""
    run = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "overlap-on", str(RINGS), str(tmp_path / "o2"), *COARSE], ranks=2)
    assert run.returncode == 0, run.stderr
    overlapped, early = (int(v) for v in re.search(r"overlap: (\d+) steps overlapped, (\d+) with", run.stderr).groups())
    assert overlapped >= 167 and early > overlapped // 2, run.stderr  # (the rebuilds' steps add to the 167)
    ref, got = _snapshots(rings[2]), _snapshots(tmp_path / "o2")
    assert got.keys() == ref.keys()
    for name, values in ref.items():
        assert np.array_equal(got[name], values), name
    assert (tmp_path / "o2" / "diagnostics.csv").read_text() == (rings[2] / "diagnostics.csv").read_text()
    one = _snapshots(rings[None])
    for name, values in one.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name


BULLET = ROOT / "scenarios" / "basalt_bullet_300_3d.toml"
#: tests/reference_run.py's coarse 3D bullet (2,904 particles), float64, to 10 us: 97 steps, 684 damaged
BULLET_SHORT = ['simulation.precision="float64"', "bodies.0.dx=2e-3", "bodies.1.dx=2e-3",
                "bodies.1.shape.min=[0.0, -0.012, -0.012]", "bodies.1.shape.max=[0.04, 0.012, 0.012]",
                "simulation.t_end=1e-5", "simulation.output_interval=1e-5"]


@pytest.fixture(scope="module")
def bullet(tmp_path_factory):
    """The coarse bullet (BULLET_SHORT) on one rank: its output folder."""
    out = tmp_path_factory.mktemp("bullet") / "bNone"
    one = _mpi(["run", str(BULLET), "--out", str(out), "--no-progress", "--device", "cpu",
                *[a for o in BULLET_SHORT for a in ("--set", o)]])
    assert one.returncode == 0, one.stderr
    return out


@needs_mpi
def test_the_3d_bullet_over_two_ranks_agrees_with_one(bullet, tmp_path):
    """3D, strength, corrected gradients, artificial stress and Grady-Kipp damage with explicit
    flaws (the ghosts carry none: their owners' damage limits the step): 2 ranks within 1e-10 of
    one rank, damage and the step count included (measured 1.2e-13). The 2 ranks cut the particles
    by count again at every rebuild (tests/mpi_runs.py ``recut``), not only past 10 % imbalance:
    the collective cut of particles that have migrated, and the second migration after it."""
    two = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "recut", str(BULLET), str(tmp_path / "b2"), *BULLET_SHORT], ranks=2)
    assert two.returncode == 0, two.stderr
    rebuilds, cuts = (int(v) for v in re.search(r"(\d+) rebuilds \(migration, ghosts\), (\d+) cuts", two.stderr).groups())
    assert cuts == rebuilds >= 2, two.stderr
    ref, got = _snapshots(bullet), _snapshots(tmp_path / "b2")
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name
    assert [r["step"] for r in _diagnostics(tmp_path / "b2")] == [r["step"] for r in _diagnostics(bullet)]


@needs_mpi
def test_the_3d_bullet_with_particles_migrating_at_every_rebuild_agrees_with_one(bullet, tmp_path):
    """The coarse bullet on 2 ranks whose cut moves by one halo width before every rebuild
    (tests/mpi_runs.py ``shift``): hundreds of particles with their flaws, damage and history
    migrate each time, taken from and put into the device arrays (engine.py ``_Resident``), the
    counts then call for a new cut; within 1e-10 of one rank (as the test above), the same steps
    (measured: 1,176 of the 2,904 particles migrated at the rebuild after the start, 1.2e-13)."""
    two = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "shift", str(BULLET), str(tmp_path / "s2"), *BULLET_SHORT], ranks=2)
    assert two.returncode == 0, two.stderr
    rebuilds, cuts = (int(v) for v in re.search(r"(\d+) rebuilds \(migration, ghosts\), (\d+) cuts", two.stderr).groups())
    migrated = int(re.search(r"shift: (\d+) particles migrated", two.stderr).group(1))
    assert rebuilds >= 2 and cuts >= 2 and migrated >= 100 * (rebuilds - 1), two.stderr
    ref, got = _snapshots(bullet), _snapshots(tmp_path / "s2")
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name
    assert [r["step"] for r in _diagnostics(tmp_path / "s2")] == [r["step"] for r in _diagnostics(bullet)]


BLOCK_ON_A_FLOOR = """[simulation]
dimension = 2
t_end = 0.03
output_interval = 0.03
precision = "float64"
gravity = [0.0, -9.81]
[materials.soft]
base = "basalt"
eos = "linear"
rho0 = 2650.0
bulk_modulus = 1.0e5
shear_modulus = 6.0e4
yield_stress = 0.0
weibull_k = 0.0
[[bodies]]
name = "block"
material = "soft"
dx = 0.01
velocity = [0.0, -30.0]
shape = { type = "rectangle", min = [0.0, 0.0], max = [0.1, 0.05] }
[[boundaries]]
type = "wall"
point = [0.0, 0.0]
normal = [0.0, 1.0]
friction = 0.3
"""


@needs_mpi
def test_a_block_driven_into_a_floor_over_two_ranks_agrees_with_one(tmp_path):
    """The no-penetration constraint at a mirror plane (kernels/physics/boundary.py ``guard_planes``,
    ``apply_wall_contact``) with a rough floor: tests/test_wall_contact.py's block thrown at 30 m/s
    (Mach 5) onto it, 120 steps. A ghost repeats its owner's constraint on the same inputs, so 2 ranks
    agree with one within 1e-10 (the rings' reasoning; measured 4e-14), with particles on the floor
    (y = 0 exactly: the constraint acted) and none below it."""
    scenario = tmp_path / "block.toml"
    scenario.write_text(BLOCK_ON_A_FLOOR)
    for n in (None, 2):
        args = ["run", str(scenario), "--out", str(tmp_path / f"f{n}"), "--no-progress", "--device", "cpu"]
        run = _mpi(args + (["--ranks", str(n)] if n else []))
        assert run.returncode == 0, run.stderr
    ref, got = _snapshots(tmp_path / "fNone"), _snapshots(tmp_path / "f2")
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name
    y = got["VTKHDF/Points"][:, 1]
    assert y.min() == 0.0 and (y == 0.0).sum() > 0


@needs_mpi
def test_resume_on_the_same_ranks_is_bit_identical_and_on_others_agrees(rings, tmp_path):
    """Stopped after 7 chunks of 2 ranks: a manifest and one file per rank, each rank's with its
    share of the particles only (owned plus ghosts, fewer than the run's); resumed on 2 ranks
    (rank 0 reads the manifest alone, start.py ``WholeRun.from_manifest``: shown here without the
    rank files; each rank its own file) bit-identical to the uninterrupted 2-rank run, on 3 (the
    files' owned particles gathered, cut again) within the 1e-10 of the agreement test."""
    cut = tmp_path / "cut"
    stop = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "interrupt", str(RINGS), str(cut), "7", *COARSE], ranks=2)
    assert stop.returncode == 130, stop.stderr
    assert (cut / "checkpoint.h5").is_file() and not (cut / "particles.vtkhdf").exists()
    with h5py.File(cut / "checkpoint.h5") as f:
        assert f.attrs["ranks"] == 2 and "state" not in f
        parts, total = json.loads(f.attrs["parts"]), int(f.attrs["n_particles"])
    owned = 0
    for name in parts:
        with h5py.File(cut / name) as f:
            owned += int(f.attrs["n_owned"])
            assert f["state/position"].shape[0] < total
    assert owned == total
    other = tmp_path / "other"
    shutil.copytree(cut, other)
    manifest_only = tmp_path / "manifest"  # what rank 0 reads of a resume on as many ranks: the manifest
    manifest_only.mkdir()
    shutil.copy(cut / "checkpoint.h5", manifest_only)
    whole = WholeRun.from_manifest(manifest_only / "checkpoint.h5", "cpu")
    assert whole.n_particles == total and whole.step_count == 70 and whole.state is None
    assert whole.watchdog.baseline == _baseline(rings[2])
    again = _mpi(["resume", str(cut), "--no-progress", "--device", "cpu", "--ranks", "2"])
    assert again.returncode == 0, again.stderr
    assert "resuming in" in again.stderr and "step 70" in again.stderr, again.stderr
    a, b = _snapshots(rings[2]), _snapshots(cut)
    assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)
    assert (rings[2] / "diagnostics.csv").read_text() == (cut / "diagnostics.csv").read_text()
    three = _mpi(["resume", str(other), "--no-progress", "--device", "cpu", "--ranks", "3"])
    assert three.returncode == 0, three.stderr
    c = _snapshots(other)
    for name, values in a.items():
        assert np.abs(c[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name


@needs_mpi
def test_a_failing_rank_stops_the_job_with_a_message(tmp_path):
    run = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "fail", str(RINGS), str(tmp_path / "f"), *COARSE], ranks=2)
    assert run.returncode != 0
    assert "rank 1 of 2 failed in 'chunk': RuntimeError: injected failure; stopping every rank" in run.stderr, \
        run.stderr


@needs_mpi
def test_a_bad_first_time_step_at_the_ranks_start_stops_every_rank(tmp_path):
    """The first dt comes from the ranks' first evaluation (engine.py ``initialize``): every rank
    finds the same and stops; rank 0 reports it as the one-device run does (exit 3), no rank
    hangs, nothing is written."""
    run = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "firststep", str(RINGS), str(tmp_path / "d"), *COARSE], ranks=2)
    assert run.returncode == 3, run.stderr
    assert run.stderr.count("the initial time step is bad (injected)") == 1, run.stderr
    assert "MPI_Abort" not in run.stderr and not (tmp_path / "d").exists()


@needs_mpi
def test_bodies_overlapping_at_the_ranks_start_warn_as_on_one(tmp_path):
    """Two 1D bodies overlapping by 0.5 mm (dx 0.1 mm): the ranks' start (each its owned
    particles' overlaps, their neighbours its local particles, named by global id: engine.py
    ``overlaps``) warns as the one-device start does, the same line on 1 and 3 ranks."""
    scenario = tmp_path / "overlap.toml"
    scenario.write_text("[simulation]\ndimension = 1\nt_end = 1e-7\nmax_steps = 2\n" + "".join(
        f'[[bodies]]\nname = "{name}"\nmaterial = "aluminium"\ndx = 1e-4\n'
        f'shape = {{ type = "segment", start = {lo}, end = {hi} }}\n' for name, lo, hi in (("a", 0.0, 2e-3),
                                                                                    ("b", 1.5e-3, 3e-3))))
    lines = {}
    for n in (None, 3):
        args = ["run", str(scenario), "--out", str(tmp_path / f"o{n}"), "--no-progress", "--device", "cpu"]
        run = _mpi(args + (["--ranks", str(n)] if n else []))
        assert run.returncode == 0, run.stderr
        lines[n] = [line for line in run.stderr.splitlines() if line.startswith("warning:")]
    assert len(lines[None]) == 1 and "bodies 'a' and 'b' overlap at the start: 10 particles" in lines[None][0]
    assert lines[3] == lines[None]


@needs_mpi
def test_bad_input_over_ranks_stops_before_anything_runs(tmp_path):
    """Every rank reads the scenario; rank 0 alone reports (exit 2, the key named), nothing written."""
    run = _run(tmp_path / "s", 2, extra=["simulation.cfl=7"])
    assert run.returncode == 2, run.stderr
    assert run.stderr.count("cfl") == 1, run.stderr  # rank 0 says it; the other stops quietly
    assert not (tmp_path / "s").exists()


@needs_mpi
def test_summation_density_and_adaptive_h_over_three_ranks_agree_with_one(tmp_path):
    """Sod's shock tube (1D, summation density: three halo layers; adaptive h: the halo sized by
    the largest h at each rebuild, rebuilt once h has grown: 7 rebuilds) in float64 to t = 0.05
    (its t_end is 0.2): 3 ranks within 1e-10 of one rank (the rings' reasoning)."""
    sod = ROOT / "scenarios" / "sod_shock_tube.toml"
    short = ['simulation.precision="float64"', "simulation.t_end=0.05", "simulation.output_interval=0.05"]
    for n in (None, 3):
        args = ["run", str(sod), "--out", str(tmp_path / f"sod{n}"), "--no-progress", "--device", "cpu",
                *[a for o in short for a in ("--set", o)]] + (["--ranks", str(n)] if n else [])
        run = _mpi(args)
        assert run.returncode == 0, run.stderr
    ref, got = _snapshots(tmp_path / "sodNone"), _snapshots(tmp_path / "sod3")
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name


@needs_mpi
def test_a_watchdog_stop_on_rank_0_releases_the_ranks(tmp_path):
    """The watchdog runs on the gathered particles; its stop (exit 3, the diagnosis) ends every rank."""
    run = _run(tmp_path / "w", 2, extra=["simulation.domain_factor=0.001"])
    assert run.returncode == 3, run.stderr
    assert "particles left the domain" in run.stderr and "of body 'left_ring'" in run.stderr, run.stderr


ROD = ROOT / "scenarios" / "tensile_rod.toml"


@needs_mpi
def test_a_fracture_run_over_two_ranks_breaks_as_on_one(tmp_path):
    """The tensile rod (explicit flaws, damage) broken in two by 2 us: over 2 ranks the fragments
    (found on the gathered particles) are those of the one-rank run: the same count, the largest
    fragment's mass within 1e-6 relative, far inside the spread over flaw seeds (its mass
    fraction over seeds 0-3: 0.333 to 0.467, sample standard deviation 0.066; benchmarks/results/
    journal.md, 2026-12-24p), the same total and fully damaged masses."""
    short = ["simulation.t_end=2e-6", "simulation.output_interval=2e-6"]
    runs = {}
    for n in (None, 2):
        out = tmp_path / f"rod{n}"
        args = ["run", str(ROD), "--out", str(out), "--no-progress", "--device", "cpu",
                *[a for o in short for a in ("--set", o)]] + (["--ranks", str(n)] if n else [])
        run = _mpi(args)
        assert run.returncode == 0, run.stderr
        lines = (out / "fragments.csv").read_text().splitlines()
        totals = [line for line in lines if line.startswith("# totals")][0]
        rows = list(csv.DictReader(line for line in lines if not line.startswith("#")))
        runs[n] = totals, rows
    (t1, one), (t2, two) = runs[None], runs[2]
    assert len(one) == len(two) >= 2
    assert t1 == t2
    masses = sorted(float(r["mass"]) for r in one)
    assert abs(max(float(r["mass"]) for r in two) - masses[-1]) <= 1e-6 * masses[-1]


def _rod_run(out: Path, ranks: int | None, overrides: list[str]):
    args = ["run", str(ROD), "--out", str(out), "--no-progress", "--device", "cpu",
            *[a for o in overrides for a in ("--set", o)]] + (["--ranks", str(ranks)] if ranks else [])
    return _mpi(args)


def _rod_overrides(rate: float, dx: float, t_end: float, interval: float) -> list[str]:
    g = f"[[{rate},0,0],[0,0,0],[0,0,0]]"
    return (['simulation.precision="float64"', f"simulation.t_end={t_end}", f"simulation.output_interval={interval}"]
            + [f"bodies.{i}.velocity.gradient={g}" for i in range(3)] + [f"bodies.{i}.dx={dx}" for i in range(3)])


#: A wide rod for the crack front: the rod's three bodies 20 mm long (x, pulled along it) and 40 mm
#: wide (y), dx = 1 mm (800 particles), so that the 2 ranks' cut (across the longest extent) is
#: y = 0 and the crack, normal to x, must run across it; probabilistic flaws with a wide scatter of
#: the weakest flaws (Weibull m = 2, k = 1e15 m^-2) at 1e3 1/s: a few particles crack first and the
#: front carries the cracks on into their neighbours
WIDE_ROD = [*_rod_overrides(1e3, 1e-3, 2e-6, 1e-6), 'materials.brittle_basalt.flaw_model="probabilistic"',
            "materials.brittle_basalt.weibull_m=2", "materials.brittle_basalt.weibull_k=1e15",
            "bodies.0.shape.min=[-0.01,-0.02]", "bodies.0.shape.max=[-0.003,0.02]",
            "bodies.1.shape.min=[-0.003,-0.02]", "bodies.1.shape.max=[0.003,0.02]",
            "bodies.2.shape.min=[0.003,-0.02]", "bodies.2.shape.max=[0.01,0.02]",
            "boundaries.0.region.min=[-0.011,-0.021]", "boundaries.0.region.max=[-0.008,0.021]",
            "boundaries.1.region.min=[0.008,-0.021]", "boundaries.1.region.max=[0.011,0.021]"]


@needs_mpi
def test_the_crack_front_crosses_the_ranks_edge(tmp_path):
    """Probabilistic flaws with the crack front (kernels/physics/damage.py ``build_front``) on
    :data:`WIDE_ROD`, float64, to 2 us (38 steps): on 2 ranks cut at y = 0, across the crack's
    path, the front reads a ghost neighbour's damage and whether its owner has flaws as one rank
    reads that particle, so the damage is the one-rank run's exactly (the front's test is a
    threshold: a round-off difference in a neighbour's stress could flip it, so the test asks for
    equality, measured: every field equal to the bit) and every other field within 1e-10 of its
    largest value (the agreement tests' round-off bound). The front matters here: without it
    the one-rank damage differs by 1 at some particles at 2 us (asserted), and so did the 2-rank
    run when ghosts counted as flawless (the 2-rank fully damaged count 227 against 228)."""
    folders = {}
    runs = (("one", None, []), ("two", 2, []), ("off", None, ["materials.brittle_basalt.crack_front=0"]))
    for name, n, extra in runs:
        run = _rod_run(tmp_path / name, n, WIDE_ROD + extra)
        assert run.returncode == 0, run.stderr
        assert "warning" not in run.stderr, run.stderr
        folders[name] = _snapshots(tmp_path / name)
    ref, got, off = folders["one"], folders["two"], folders["off"]
    damage = "VTKHDF/PointData/damage"
    assert np.abs(off[damage] - ref[damage]).max() > 0.5  # the front changes the cracks
    assert ref[damage].max() == 1.0
    np.testing.assert_array_equal(got[damage], ref[damage])
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name


#: the tensile rod with tensor damage (explicit flaws), dx = 1 mm (600 particles), 1e4 1/s to 1.5 us (30 steps)
TENSOR_ROD = [*_rod_overrides(1e4, 1e-3, 1.5e-6, 5e-7), 'materials.brittle_basalt.damage_model="tensor"']


@needs_mpi
def test_tensor_damage_over_two_ranks_agrees_with_one_and_resumes(tmp_path):
    """Tensor damage (``damage_model = "tensor"``: the damage tensor, an optional state field,
    migrates with its particle, its ghosts take it before every step: their carried stress reads
    it) on the tensile rod, float64: 2 ranks within 1e-10 of one rank (the agreement tests' bound;
    measured: equal to the bit), the damage tensor in the snapshots; stopped after 2 chunks of 10
    steps (the rank files hold the damage tensor) and resumed on the same 2 ranks bit-identical to
    the uninterrupted 2-rank run."""
    for name, n in (("one", None), ("two", 2)):
        run = _rod_run(tmp_path / name, n, TENSOR_ROD)
        assert run.returncode == 0, run.stderr
    ref, got = _snapshots(tmp_path / "one"), _snapshots(tmp_path / "two")
    tensor = "VTKHDF/PointData/damage_tensor"
    assert tensor in ref and np.abs(ref[tensor]).max() > 0.99  # cracks formed
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name
    cut = tmp_path / "cut"
    stop = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "interrupt", str(ROD), str(cut), "2", *TENSOR_ROD], ranks=2)
    assert stop.returncode == 130, stop.stderr
    with h5py.File(cut / "checkpoint.h5") as f:
        parts = json.loads(f.attrs["parts"])
    for name in parts:
        with h5py.File(cut / name) as f:
            assert f["state/damage_tensor"].shape == f["state/position"].shape[:1] + (3, 3)
    again = _mpi(["resume", str(cut), "--no-progress", "--device", "cpu", "--ranks", "2"])
    assert again.returncode == 0, again.stderr
    assert "step 20" in again.stderr, again.stderr
    resumed = _snapshots(cut)
    assert resumed.keys() == got.keys() and all(np.array_equal(resumed[k], got[k]) for k in got)


@needs_mpi
def test_reordering_by_cell_over_two_ranks_agrees_with_one_and_resumes(tmp_path):
    """``sph.reorder_interval`` = 25 on the rings: each rank permutes its owned particles into
    cell order on the one-device run's steps (0, 25, 50, ...; engine.py ``reorder``), carrying
    every per-particle array, so the gathered outputs are within the agreement tests' 1e-10 of
    the one-rank run (which reorders all its particles on the same steps); stopped after 7 chunks
    (step 60: the rank files hold the order of step 50's reorder, not their arrival order) and
    resumed on 2 ranks bit-identical to the uninterrupted 2-rank run."""
    every = ["sph.reorder_interval=25"]
    for n in (None, 2):
        run = _run(tmp_path / f"r{n}", n, extra=every)
        assert run.returncode == 0, run.stderr
    ref, got = _snapshots(tmp_path / "rNone"), _snapshots(tmp_path / "r2")
    assert ref.keys() == got.keys()
    for name, values in ref.items():
        assert np.abs(got[name] - values).max() <= 1e-10 * max(np.abs(values).max(), 1e-300), name
    cut = tmp_path / "cut"
    stop = _mpi([str(ROOT / "tests" / "mpi_runs.py"), "interrupt", str(RINGS), str(cut), "7", *COARSE, *every], ranks=2)
    assert stop.returncode == 130, stop.stderr
    with h5py.File(cut / "checkpoint.h5") as f:
        assert int(f["clock/step"][0]) == 60 and int(f["clock/reordered_at"][0]) == 50
        parts = json.loads(f.attrs["parts"])
    for name in parts:  # arrival order is ascending ids from each sender: cell order is not
        with h5py.File(cut / name) as f:
            ids = f["model/order"][:int(f.attrs["n_owned"])]
            assert np.count_nonzero(np.diff(ids) < 0) > 5
    again = _mpi(["resume", str(cut), "--no-progress", "--device", "cpu", "--ranks", "2"])
    assert again.returncode == 0, again.stderr
    resumed = _snapshots(cut)
    assert resumed.keys() == got.keys() and all(np.array_equal(resumed[k], got[k]) for k in got)
    assert (cut / "diagnostics.csv").read_text() == (tmp_path / "r2" / "diagnostics.csv").read_text()
