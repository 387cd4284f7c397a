"""The overlapped step of a decomposed run (sphwarp/parallel/overlap.py, kernels/neighbors/overlap.py)
without MPI: its kernels against NumPy, and the step itself against the plain step on one device.

A rank's stepper treats its rows from ``signal_rows`` on as ghosts; with no exchange to wait for
(``finish_exchange`` does nothing) the overlapped step must give the plain step's state to the
bit, whichever rows are called ghosts: each row of each pass is computed once from the same
inputs in the same order (overlap.py). The runs over MPI ranks, with the exchange between the
halves, are in tests/test_parallel.py.
"""

from pathlib import Path

import numpy as np
import pytest
import warp as wp

from sphwarp import Simulation
from sphwarp.kernels.neighbors import overlap as overlap_kernels
from sphwarp.kernels.device.types import real_types
from sphwarp.parallel.comm import SerialComm
from sphwarp.parallel.engine import RankStepper
from sphwarp.stepping.neighbors import NeighborGrid
from sphwarp.stepping.state import Clock, State

ROOT = Path(__file__).resolve().parents[1]
SKIP = overlap_kernels.SKIP


def _list(rng, precision: str, lanes: int, short: bool):
    """A neighbour list of 60 random points in a unit-spacing 3D box (``short``: a capacity below
    the largest count, so that some rows overflow)."""
    T = real_types(precision)
    n = 60
    x = rng.uniform(0.0, 4.0, (n, 3))
    h = rng.uniform(0.6, 0.8, n)
    xa = wp.array(x.astype(T.np_dtype), dtype=T.vec3, device="cpu")
    ha = wp.array(h.astype(T.np_dtype), dtype=T.Real, device="cpu")
    h_max = wp.array([h.max()], dtype=T.Real, device="cpu")
    g = NeighborGrid(3, 2.0 * h.max(), 8, n, precision, "cpu", list_capacity=n, lanes=lanes)
    g.build(xa)
    g.build_list(xa, ha, h_max)
    if short:
        g._allocate(lanes * ((int(g.counts().max()) - 1) // lanes))
        g.build_list(xa, ha, h_max)
    return g


@pytest.mark.parametrize("precision", ["float32", "float64"])
@pytest.mark.parametrize("lanes", [1, 2])
@pytest.mark.parametrize("short", [False, True], ids=["full", "short"])
def test_split_rows_against_numpy(rng, precision, lanes, short):
    """``split_rows`` after a build: interior = owned row, held in full, no neighbour >= n_owned,
    from the list's (capacity, n) table; the counts' copies as its docstring says; without a build
    since (``seen`` = the build count) the interior rows are kept and ``early`` decides
    ``count_boundary``."""
    K = overlap_kernels.build(precision)
    g = _list(rng, precision, lanes, short)
    n, n_owned = g.n, 35
    table, count, owner = g.table(), g.counts(), g.owner.numpy()
    held = count <= g.capacity
    ghost_neighbour = np.array([bool(held[r]) and bool((table[:count[r], r] >= n_owned).any()) for r in range(n)])
    interior = (owner < n_owned) & held & ~ghost_neighbour
    assert interior.any() and (~interior & (owner < n_owned)).any()  # both kinds of owned row
    assert (~held).any() == short

    def split(seen: int, early: int, preset=None):
        arrays = dict(dtype=wp.int32, device="cpu")
        inside = wp.array(np.zeros(n, np.int32) if preset is None else preset.astype(np.int32), **arrays)
        c_in, c_bd = wp.zeros(n, **arrays), wp.zeros(n, **arrays)
        wp.launch(K.split_rows, dim=n, inputs=[g.count, g.owner, g.nbr, g.capacity, lanes, n_owned, g.build_count,
                                               wp.array([seen], **arrays), early],
                  outputs=[inside, c_in, c_bd], device="cpu")
        return inside.numpy(), c_in.numpy(), c_bd.numpy()

    builds = g.list_builds()
    for early in (0, 1):  # a build since the last split: every row after the exchange
        inside, c_in, c_bd = split(builds - 1, early)
        assert np.array_equal(inside, interior.astype(np.int32))
        assert np.array_equal(c_in, np.where(interior, count, SKIP))
        assert np.array_equal(c_bd, count)
    preset = rng.integers(0, 2, n)  # no build since: the rows found then stay, whatever they were
    inside, c_in, c_bd = split(builds, 1, preset)
    assert np.array_equal(inside, preset)
    assert np.array_equal(c_in, np.where(preset == 1, count, SKIP))
    assert np.array_equal(c_bd, np.where(preset == 1, SKIP, count))
    assert np.array_equal(split(builds, 0, preset)[2], count)  # nothing ran early: every row after


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_pack_rows_against_numpy(rng, precision):
    """``pack_rows`` from ``first``: (x, h) and (v, m/rho) in the two planes, exactly (the
    correctly rounded quotient, as begin_step's); the rows before ``first`` untouched."""
    T = real_types(precision)
    K = overlap_kernels.build(precision)
    n, first = 12, 7
    x, v = rng.normal(size=(n, 3)).astype(T.np_dtype), rng.normal(size=(n, 3)).astype(T.np_dtype)
    h, rho, m = (rng.uniform(0.5, 2.0, n).astype(T.np_dtype) for _ in range(3))
    vec4 = wp.types.vector(4, T.Real)
    packed = wp.array(np.full((2 * n, 4), -1.0, T.np_dtype), dtype=vec4, device="cpu")
    real = dict(dtype=T.Real, device="cpu")
    wp.launch(K.pack_rows, dim=n - first,
              inputs=[first, wp.array(x, dtype=T.vec3, device="cpu"), wp.array(v, dtype=T.vec3, device="cpu"),
                      wp.array(h, **real), wp.array(rho, **real), wp.array(m, **real)],
              outputs=[packed], device="cpu")
    got = packed.numpy()
    rows = np.arange(first, n)
    assert np.array_equal(got[rows], np.column_stack([x[rows], h[rows]]))
    assert np.array_equal(got[n + rows], np.column_stack([v[rows], m[rows] / rho[rows]]))
    assert (got[:first] == -1.0).all() and (got[n:n + first] == -1.0).all()


#: tests/reference_run.py's coarse 3D bullet (2,904 particles: strength, corrected gradients,
#: artificial stress, damage with flaws), float64; the block on a floor (mirror plane, friction)
CASES = {
    "bullet": (ROOT / "scenarios" / "basalt_bullet_300_3d.toml",
               ['simulation.precision="float64"', "bodies.0.dx=2e-3", "bodies.1.dx=2e-3",
                "bodies.1.shape.min=[0.0, -0.012, -0.012]", "bodies.1.shape.max=[0.04, 0.012, 0.012]"], 40),
    "rings": (ROOT / "scenarios" / "colliding_rings.toml",
              ['simulation.precision="float32"', "bodies.0.dx=2e-3", "bodies.1.dx=2e-3"], 60),
}


@pytest.mark.parametrize("case", list(CASES))
def test_the_overlapped_step_is_the_plain_step(case, device):
    """The first half of the particles owned, the rest taken for ghosts: ``step_overlapped``
    (interior rows of the velocity gradient before the exchange's end, the list rebuilt on the
    device at some steps) against ``step``, every state field and the clock to the bit (on CUDA
    too: the launches are the CUDA build's, with its lanes)."""
    path, overrides, steps = CASES[case]
    sim = Simulation.from_file(path, overrides=overrides, device=device)
    n = sim.n_particles
    runs = []
    for overlapped in (False, True):
        st = RankStepper(sim.model, sim.config, h_max=sim.initial_h_max, launch=sim.launch)
        st.comm, st.signal_rows = SerialComm(), n // 2
        states = [State(n, sim.precision, sim.device, sim.config.tensor_damage) for _ in range(2)]
        states[0].copy_from(sim.state)
        clock = Clock(sim.precision, sim.device)
        for name in ("time", "dt", "dt_cfl", "t_stop", "step", "dt_signal", "h_max"):
            wp.copy(getattr(clock, name), getattr(sim.clock, name))
        early = 0
        for _ in range(steps):
            a, b = states
            if overlapped:
                early += st.step_overlapped(a, b, clock, lambda: None)
            else:
                st.step(a, b, clock)
            states = [b, a]
        runs.append((st, states[0], clock, early))
    (plain, ref, ref_clock, _), (st, got, clock, early) = runs
    assert st.can_split and early == steps - 1  # all but the first (its list is built in it)
    interior = st._split_state.interior.numpy()
    assert 0 < interior.sum() < n // 2  # interior rows and owned rows beside the "ghosts"
    assert st.grid.list_builds() >= 2 and st.grid.list_builds() == plain.grid.list_builds()  # rebuilt on the way
    for name, arr in ref.arrays().items():
        assert np.array_equal(getattr(got, name).numpy(), arr.numpy()), name
    for name in ("time", "dt", "step", "dt_signal"):
        assert np.array_equal(getattr(clock, name).numpy(), getattr(ref_clock, name).numpy()), name


class Loopback:
    """A comm whose one peer (rank 1) is itself: what is sent to it arrives in its receive buffers."""

    def post_receives(self, recvs):
        self.recvs = recvs
        return []

    def post_sends(self, sends):
        for p, bufs in sends.items():
            for f, buf in enumerate(bufs):
                self.recvs[p][f][...] = buf
        return []

    def wait_all(self, requests):
        pass

    def exchange_fields(self, sends, recvs):
        self.post_receives(recvs)
        self.post_sends(sends)


@pytest.mark.parametrize("consecutive", [True, False], ids=["consecutive", "scattered"])
def test_the_exchange_in_two_halves_is_the_refresh(rng, device, consecutive):
    """``HaloExchange.start`` + ``finish`` (on CUDA: the copies on the exchange's stream, events
    between it and the device's) against ``refresh`` and the plan: ghost slot recv[k] takes owned
    slot send[k], with a launch that writes another array's owned rows between the halves."""
    from sphwarp.kernels.neighbors import reorder as reorder_kernels
    from sphwarp.parallel.halo import HaloExchange, RankPlan

    T = real_types("float64")
    n_owned, n_ghosts = 10, 4
    send = np.array([2, 5, 7, 3])
    recv = n_owned + (np.arange(n_ghosts) if consecutive else np.array([2, 0, 3, 1]))
    plan = RankPlan(owned=np.arange(n_owned), ghosts=np.arange(n_owned, n_owned + n_ghosts), recv={1: recv},
                    send={1: send})
    gathers = reorder_kernels.build("float64").gathers

    def gather_for(dtype):
        return next(k for key, k in gathers.items() if wp.types.types_equal(dtype, key))

    def fields():
        return [wp.array(rng.normal(size=(n_owned + n_ghosts, 3)), dtype=T.vec3, device=device),
                wp.array(rng.normal(size=n_owned + n_ghosts), dtype=T.Real, device=device)]

    ref, got = fields(), fields()
    for a, b in zip(got, ref):
        wp.copy(a, b)
    halo = HaloExchange(Loopback(), plan, ref, gather_for)
    halo.refresh(ref)
    other = wp.zeros(n_owned + n_ghosts, dtype=T.Real, device=device)
    for _ in range(2):  # (the second: the exchange's stream and events made already)
        halo.start(got)
        other.fill_(1.0)  # work of the device between the halves
        halo.finish(got)
    for a, b in zip(got, ref):
        values = b.numpy()
        assert np.array_equal(a.numpy(), values)
        assert np.array_equal(values[recv], values[send])
