"""One rank's part of a decomposed run: its owned particles and ghosts, their stepper and clock,
on this rank's device (the CPU, or one GPU per rank: the CLI's ``cuda:(local rank mod GPU count)``).

No rank holds the whole run here. A rank knows the run's constants (a :class:`RunFacts`: the
scenario, the step configuration, the materials, the first clock, the watchdog's baseline:
rank 0's, broadcast once) and its particles: the owned ones (every model and state field, the
flaws, the global id: rows.py), then the ghosts. The decomposition lives in the particles'
boxes (the recursive coordinate bisection's, the same on every rank). A rebuild
(:meth:`RankEngine.rebuild`, collective) happens at the start and whenever some owned particle
has moved too far for the ghosts (``RankStepper``): the particles outside their rank's box
migrate to the box's rank (one all-to-all); when the owned counts then differ from their mean by
more than 10 % the particles are cut again (decompose.py ``parallel_bisect``, reductions only)
and migrate to their new ranks; then each rank sends each other rank its particles within the
halo of that rank's box (the ghosts; halo.py) and builds a fresh stepper. Between rebuilds a
step is: the ghosts refreshed from their owners (on CUDA while the step's launches that need no
ghost run: overlap.py, ``OVERLAP``), the one-device step of
sphwarp/stepping/stepper.py over owned and ghost particles, whose time step comes from one
reduction over the ranks of the owned particles' CFL and damage limits (:class:`RankStepper`):
ghosts stay out of the momentum loop's dt reduction (``Stepper.signal_rows``) and carry no
flaws, so they add no damage limit. The crack front (probabilistic flaws) evaluates the owned
particles only and reads of a ghost neighbour its damage (refreshed) and whether its owner has
flaws (``Stepper.front_flaw_offsets``), as the one-device front reads that particle.

Through a rebuild the owned particles stay on the device (:class:`_Resident`): the host reads
their positions, ids and flaw counts; the rows that travel (migrants, ghosts) are gathered on the
device and sent as bytes, one ``Alltoallv`` an exchange (rows.py ``pack``).

Diagnostics (:meth:`RankEngine.partial_diagnostics`) and the watchdog (:meth:`RankEngine.check`)
run on each rank's owned particles; rank 0 reduces (parallel/simulation.py). A checkpoint is one
file per rank (parallel/checkpoint.py) holding all of the engine, so a resume on the same number
of ranks continues bit for bit.
"""

from __future__ import annotations

import numpy as np
import warp as wp

import dataclasses
from types import SimpleNamespace

from sphwarp.kernels.device.types import real_types
from sphwarp.kernels.neighbors import halo as halo_kernels
from sphwarp.parallel import rows as particle_rows
from sphwarp.parallel.decompose import box_distance, locate, parallel_bisect
from sphwarp.parallel.halo import LAYERS, HaloExchange, RankPlan
from sphwarp.parallel.overlap import OverlappedStep
from sphwarp.run.watchdog import baseline_of
from sphwarp.simulation import Simulation
from sphwarp.stepping.state import Clock, Model, State
from sphwarp.stepping.stepper import Stepper

CLOCK_ARRAYS = ("time", "dt", "dt_cfl", "t_stop", "step", "dt_signal", "h_max", "reordered_at")


#: the phases of a rebuild (:meth:`RankEngine.rebuild`) whose wall times ``RankEngine.rebuild_phases``
#: sums (s): what the host reads of the owned particles, their migration by box, the counts and a new
#: cut with its migration, the ghosts' selection and exchange, the new device arrays (model, states),
#: the stepper (with its neighbour grid and list), the halo exchange
REBUILD_PHASES = ("rows", "migrate", "cut", "ghosts", "arrays", "stepper", "exchange")

#: a rebuild cuts the particles again where the owned counts differ from their mean by more than this
IMBALANCE = 0.10
#: whether a step overlaps the ghosts' exchange with the work that needs no ghost (overlap.py):
#: None on CUDA devices only (on the CPU, whose launches run as they are made, it gains nothing;
#: tests/mpi_runs.py sets it there)
OVERLAP: bool | None = None

#: the state fields a step reads of its input state (``Stepper.step``: ``begin_step``'s inputs;
#: the rest, pressure, sound speed and the rates, it writes before it reads them), which the
#: ghosts take from their owners before every step; the XSPH velocity and the distension only
#: where the run has XSPH or porosity
STEP_INPUTS = ("position", "velocity", "acceleration", "internal_energy", "energy_rate", "density", "density_carry",
               "smoothing_length", "deviatoric_stress", "damage", "active_flaws", "plastic_strain")


def exchanged_fields(config) -> tuple[str, ...]:
    """The state fields of :data:`STEP_INPUTS` a run of ``config`` (StepperConfig) refreshes in its ghosts
    (with tensor damage its damage tensor too: a ghost's carried stress reads it)."""
    return (STEP_INPUTS + (("xsph_velocity",) if config.xsph > 0.0 else ())
            + (("distension",) if config.porosity else ()) + (("damage_tensor",) if config.tensor_damage else ()))


class RankStepper(OverlappedStep, Stepper):
    """The one-device stepper whose time step is the minimum over the ranks (one allreduce a step,
    which also carries the largest displacement since the decomposition), with the step around
    the halo exchange of overlap.py."""

    comm = None
    probe: State | None = None  # the state the step writes (its positions measure the displacement)
    x0: wp.array | None = None  # owned positions at the decomposition (m)
    moved: wp.array | None = None  # their largest displacement since (m), one value
    h_owned: wp.array | None = None  # their largest smoothing length (m), one value (adaptive h)
    h_cut = 0.0  # h_max at the decomposition (m)
    margin = np.inf  # the halo's margin (m): re-decompose before the pair reach can pass it
    redecompose_due = False

    def choose_dt(self, clock: Clock) -> None:
        """The CFL step from the minimum over the ranks; with adaptive h, ``clock.h_max`` the largest
        h over the ranks' owned particles (the one-device run's value). Due for a new cut once the
        reach can have grown past the margin: twice the largest displacement plus twice the growth
        of h_max (the support is 2 h)."""
        n_owned = 0 if self.x0 is None else self.x0.shape[0]
        moved, h_max = 0.0, self.h_cut
        if self.probe is not None and n_owned:
            K = halo_kernels.build(self.model.precision)
            self.moved.zero_()
            wp.launch(K.max_displacement, dim=n_owned, inputs=[self.probe.position, self.x0], outputs=[self.moved],
                      device=self.device)
            moved = float(self.moved.numpy()[0])
            if self.config.adaptive_h:
                self.h_owned.zero_()
                wp.launch(K.max_value, dim=n_owned, inputs=[self.probe.smoothing_length], outputs=[self.h_owned],
                          device=self.device)
                h_max = float(self.h_owned.numpy()[0])
        signal = clock.dt_signal.numpy()
        reduced = self.comm.allreduce_min(np.array([float(signal[0]), -moved, -h_max]))
        clock.dt_signal.assign(np.array([reduced[0]], dtype=signal.dtype))
        if self.config.adaptive_h:
            clock.h_max.assign(np.array([-reduced[2]], dtype=signal.dtype))
        self.redecompose_due = 2.0 * (-reduced[1]) + 2.0 * max(0.0, -reduced[2] - self.h_cut) > self.margin
        super().choose_dt(clock)




@dataclasses.dataclass
class RunFacts:
    """What every rank knows of the run besides its particles: rank 0's, broadcast once (pickled).

    Attributes: ``scenario`` (resolved, its [device] table rank 0's), ``config`` (the
    StepperConfig), ``materials`` (the resolved Material list, material-id order), ``h0`` (the
    initial h_max, m: the stepper's cells and skin), ``clock`` (the clock's arrays by name),
    ``baseline`` (the watchdog's; None until a fresh start has computed it), ``n_particles`` (of
    the whole run), ``parts`` (a resume on as many ranks as wrote the checkpoint: each rank's
    file, else None), ``fresh`` (each rank makes its own first particles from the scenario:
    start.py; else rank 0 deals them out)."""

    scenario: object
    config: object
    materials: list
    h0: float
    clock: dict
    baseline: dict
    n_particles: int
    parts: list | None = None
    fresh: bool = False

    @classmethod
    def of(cls, whole, parts=None, fresh: bool = False) -> "RunFacts":
        """The facts of rank 0's whole-run Simulation ``whole`` (or start.py ``WholeRun``)."""
        baseline = whole.watchdog.baseline
        return cls(scenario=whole.scenario, config=whole.config, materials=whole.materials, h0=whole.initial_h_max,
                   clock={name: getattr(whole.clock, name).numpy().copy() for name in CLOCK_ARRAYS},
                   baseline=None if baseline is None else dict(baseline), n_particles=whole.n_particles, parts=parts,
                   fresh=fresh)


def rank_constants(facts: RunFacts, device) -> SimpleNamespace:
    """The run's constants on this rank's ``device`` from the scenario (no particle): launch
    settings, the materials' device table, the EOS tables, the mirror planes."""
    from sphwarp.kernels.physics import boundary as boundary_kernels
    from sphwarp.setup.build import eos_tables
    from sphwarp.setup.materials import material_params
    from sphwarp.setup.resources import resolve_device
    from sphwarp.setup.scenario import VelocityBoundary
    from sphwarp.stepping.launch import LaunchSettings
    from sphwarp.stepping.runtime import init_warp

    init_warp(device)
    dev = resolve_device(device)
    scenario = facts.scenario
    prec = scenario.simulation.precision
    T = real_types(prec)
    Plane = boundary_kernels.build(prec).Plane
    planes = []
    for b in scenario.boundaries:
        if not isinstance(b, VelocityBoundary):
            p = Plane()
            p.normal = b.normal
            p.offset = float(np.dot(b.normal, b.point))
            p.friction = b.friction
            planes.append(p)
    return SimpleNamespace(
        device=dev, precision=prec, dimension=scenario.simulation.dimension, types=T,
        launch=LaunchSettings.resolve(dev, prec, scenario.device),
        materials=wp.array([material_params(m, prec) for m in facts.materials], dtype=T.MaterialParams, device=dev),
        eos_tables=eos_tables(scenario, facts.materials, prec, dev),
        planes=wp.array(planes, dtype=Plane, device=dev),
        material_names=scenario.material_names(), body_names=[b.name for b in scenario.bodies],
        gravity=tuple(float(c) for c in scenario.simulation.gravity))


class RankEngine:
    """This rank's particles (owned first, then ghosts), states, clock and stepper (see the module).

    ``facts``: the run's :class:`RunFacts`; ``device``: this rank's device."""

    def __init__(self, comm, facts: RunFacts, device):
        self.comm = comm
        self.facts = facts
        self.const = rank_constants(facts, device)
        self.config = facts.config
        self.scenario = facts.scenario
        if facts.n_particles < 2 * comm.size:
            from sphwarp.errors import InputError

            raise InputError(f"cannot decompose this run over ranks: {facts.n_particles} particles are too few for "
                             f"{comm.size} ranks")
        self.h0 = facts.h0
        self.layers = LAYERS + (self.config.density == "summation")
        self.clock = Clock(self.const.precision, self.const.device)
        for name, value in facts.clock.items():
            getattr(self.clock, name).assign(value)
        self._size_halo(float(facts.clock["h_max"][0]))
        self.boxes: np.ndarray | None = None
        self.plan: RankPlan | None = None
        self.decompositions = 0  # rebuilds
        self.cuts = 0  # of which cut the particles again
        self.migrated = 0  # particles this rank received from others at rebuilds (migration, cuts)
        self.rebuild_phases = dict.fromkeys(REBUILD_PHASES, 0.0)  # rebuild_seconds by phase, summed (s)
        self.exchange_seconds = 0.0  # the ghosts' refresh (halo exchange), summed over steps (s)
        self.rebuild_seconds = 0.0  # the rebuilds (migration, cuts, ghosts, steppers), summed (s)
        self.overlap = self.const.device.is_cuda if OVERLAP is None else bool(OVERLAP)
        self.overlapped_steps = 0  # steps taken with the exchange overlapped (overlap.py)
        self.early_gradient_steps = 0  # of them, with the interior rows' velocity gradient before its end
        from sphwarp.stepping.cpu_mode import SubnormalFlush

        self._subnormals = SubnormalFlush(self.const.device)

    def _size_halo(self, h_max: float) -> None:
        """One halo layer (halo.py): the list's search radius, 2 h_max plus the skin 2 h0 skin
        (SPH support 2 h), and a margin of h_max for what moves and grows before the next cut."""
        self.h_max = h_max
        self.margin = h_max
        self.width = 2.0 * h_max + 2.0 * self.h0 * self.config.neighbor_skin + self.margin

    def _cpu_mode(self):
        return self._subnormals.scope(flush=not self.const.launch.cpu_subnormals)

    # -- rebuilds -------------------------------------------------------------------------------
    def start(self, rows: dict) -> None:
        """(collective) The first decomposition of ``rows`` (any share of the particles per rank):
        cut by count, migrated, ghosts, steppers."""
        self.rebuild(rows, cut=True)

    def initialize(self) -> None:
        """(collective) After the first :meth:`start` of a fresh run (start.py): what the one-device
        Simulation does at its construction, over the ranks: the initial rates (every local
        particle; those of the ghosts are refreshed before the first step) and the first time
        step, the minimum over the ranks (``RankStepper.choose_dt``), ``simulation.dt_initial``,
        the check of the first step (the same SimulationError on every rank), then the watchdog's
        baseline (sphwarp/run/watchdog.py) by reductions: the owned particles' box, the largest
        neighbour count; set as ``facts.baseline`` on every rank."""
        from sphwarp.simulation import first_step_problem

        sim = self.scenario.simulation
        self.stepper.probe = self.states[0]  # (adaptive h: the largest owned h after the evaluation, as in a step)
        self.stepper.initialize(self.states[0], self.clock)
        if sim.dt_initial is not None:
            self.clock.set(dt=sim.dt_initial, dt_cfl=sim.dt_initial)
        self.states[1].copy_from(self.states[0])
        c = self.clock.read()
        problem = first_step_problem(c["dt"])
        if problem is not None:
            from sphwarp.errors import SimulationError

            raise SimulationError(problem)
        x = self.states[0].position.numpy()[:self.n_owned].astype(np.float64)
        h = self.states[0].smoothing_length.numpy()[:self.n_owned]
        far = self.comm.allreduce(np.concatenate([-x.min(axis=0), x.max(axis=0), [h.max()]]) if self.n_owned
                                  else np.full(7, -np.inf), "max")
        self.facts.baseline = {}
        self.__dict__.pop("_watchdog", None)
        neighbours = self.watchdog.max_neighbours()
        neighbours = None if neighbours is None else int(self.comm.allreduce(np.array([float(neighbours)]), "max")[0])
        self.facts.baseline.update(baseline_of(sim, c, float(self.clock.dt_signal.numpy()[0]), -far[:3], far[3:6],
                                               float(far[6]), neighbours))

    def _exchange(self, payload: list, template) -> list[dict | None]:
        """(collective) ``payload[r]`` (rows or None) to rank r; what every rank sent this one, by
        sender (None where nothing came), as views of one receive buffer: one ``Alltoallv`` of
        the sets packed as bytes (rows.py ``pack``). ``template``: a part of the same run (its columns)."""
        buffer, counts = particle_rows.pack(payload)
        got, got_counts = self.comm.alltoallv(buffer, counts)
        return particle_rows.unpack(got, got_counts, template.take(np.empty(0, dtype=np.int64), flaws=True)
                                    if isinstance(template, _Slots) else template)

    def _migrate(self, parts: list, dest: np.ndarray) -> list:
        """(collective) Each particle of ``parts`` (this rank's owned particles, part after part:
        :func:`_take` says what a part is) to rank ``dest``; the parts this rank then owns, in the
        order of their senders' ranks (then of their rows there), its own in its rank's place.
        Only the particles that change rank travel; where none comes or goes here, ``parts``."""
        me, size = self.comm.rank, self.comm.size
        leaving = dest != me
        payload = [None if r == me else _take(parts, np.flatnonzero(dest == r)) for r in range(size)] \
            if leaving.any() else [None] * size
        received = self._exchange(payload, parts[0])
        if not leaving.any() and all(got is None for got in received):
            return parts
        staying = _select(parts, np.flatnonzero(~leaving)) if leaving.any() else parts
        self.migrated += sum(particle_rows.size(got) for got in received if got is not None)
        owned = [*(got for got in received[:me] if got is not None), *staying,
                 *(got for got in received[me + 1:] if got is not None)]
        return owned or _select(parts[:1], np.empty(0, dtype=np.int64), keep_empty=True)

    def rebuild(self, rows: dict | None = None, cut: bool = False) -> None:
        """(collective) Migration by box, a new cut where the counts are out of balance (or
        ``cut``), the ghosts, fresh steppers. ``rows``: this rank's particles (default: its owned,
        left on the device: only their positions, ids and flaw counts come to the host, and the
        rows that travel; :class:`_Resident`)."""
        import time

        t0 = time.perf_counter()
        phases, mark = self.rebuild_phases, t0

        def lap(phase: str) -> None:
            nonlocal mark
            wp.synchronize_device(self.const.device)  # (the device's work of the phase in its time)
            now = time.perf_counter()
            phases[phase] += now - mark
            mark = now

        comm = self.comm
        parts = [_Slots(_Resident(self), np.arange(self.n_owned)) if rows is None else rows]
        lap("rows")
        if self.boxes is not None and not cut:
            dest = locate(_column(parts, "position").astype(np.float64), self.boxes)
            dest[dest < 0] = comm.rank  # (a position that is not finite: the watchdog names it)
            parts = self._migrate(parts, dest)
        lap("migrate")
        n_owned = sum(_size(p) for p in parts)
        counts = np.array(comm.allgather(n_owned), dtype=np.float64)
        if cut or counts.max() > (1.0 + IMBALANCE) * counts.mean():
            x = _column(parts, "position").astype(np.float64)
            labels, self.boxes = parallel_bisect(comm, x, _column(parts, "gid"), comm.size, self.const.dimension)
            parts = self._migrate(parts, labels)
            n_owned = sum(_size(p) for p in parts)
            self.cuts += 1
        lap("cut")
        self._size_halo(float(self.clock.h_max.numpy()[0]))
        x = _column(parts, "position").astype(np.float64)
        send, payload = {}, []
        for r in range(comm.size):
            near = np.empty(0, dtype=np.int64) if r == comm.rank else \
                np.flatnonzero(box_distance(x, self.boxes[r]) <= self.layers * self.width)
            if near.size:
                send[r] = near
            payload.append(_take(parts, near, flaws=False))
        received = self._exchange(payload, parts[0])
        recv, ghosts, at = {}, [], n_owned
        for r, got in enumerate(received):
            if r == comm.rank or got is None:
                continue
            k = particle_rows.size(got)
            recv[r] = np.arange(at, at + k)
            ghosts.append(got)
            at += k
        owned = _column(parts, "gid")
        plan = RankPlan(owned=owned, ghosts=np.concatenate([g["gid"] for g in ghosts]) if ghosts else owned[:0],
                        recv=recv, send=send)
        lap("ghosts")
        self._build([*parts, *ghosts], n_owned, plan, None, self.h_max, lap)
        self.stepper.refresh_neighbor_list()
        self.decompositions += 1
        self.rebuild_seconds += time.perf_counter() - t0

    def _build(self, parts: dict | list, n_owned: int, plan: RankPlan, x0: np.ndarray | None, h_cut: float,
               lap=lambda phase: None) -> None:
        """This rank's device arrays, model, states, stepper and exchange from ``parts``: the
        local particles (the owned ones, then the ghosts) part after part (host rows, rows.py, or
        slots of the current arrays, :class:`_Slots`), copied into the new device arrays part by
        part (slots by a gather on the device). ``x0``: the owned particles' positions at the last
        decomposition (m; None: their positions now). ``lap(phase)`` closes each of the phases
        ``arrays``, ``stepper`` and ``exchange`` (:data:`REBUILD_PHASES`)."""
        c = self.const
        dev, T = c.device, c.types
        parts = [parts] if isinstance(parts, dict) else [p for p in parts if _size(p)] or parts[:1]
        n = sum(_size(p) for p in parts)
        self.plan, self.n_owned, self.n = plan, n_owned, n

        def upload(arr: wp.array, name: str) -> wp.array:
            """``arr`` (n rows) filled with the parts' column ``name``, part after part."""
            at = 0
            for p in parts:
                k = _size(p)
                if k and isinstance(p, _Slots):
                    wp.launch(p.resident.gather(arr.dtype), dim=k, inputs=[p.resident.source(name), p.device_index()],
                              outputs=[arr[at:at + k]], device=dev)
                elif k:
                    values = p[name].astype(np.int32) if name == "gid" else np.ascontiguousarray(p[name])
                    wp.copy(arr, wp.array(values, dtype=arr.dtype, device="cpu", copy=False), dest_offset=at, count=k)
                at += k
            return arr

        dtypes = {"mass": T.Real, "material_id": wp.int32, "body_id": wp.int32, "spacing": T.Real,
                  "art_offset": T.Real, "constraint_mask": T.vec3, "constraint_velocity": T.vec3}
        arrays = {name: upload(wp.empty(n, dtype=dtypes[name], device=dev), name) for name in particle_rows.MODEL_ROWS}
        flaw_count = _column(parts, "flaw_count")
        offsets = np.concatenate([[0], np.cumsum(flaw_count)]).astype(np.int32)
        thresholds = wp.empty(int(offsets[-1]) + 1, dtype=T.Real, device=dev)
        for p, lo in zip(parts, offsets[np.cumsum([0] + [_size(p) for p in parts[:-1]])]):
            if isinstance(p, _Slots):
                p.flaws_into(thresholds[int(lo):])
            elif p["flaws"].size:
                flaws = wp.array(np.ascontiguousarray(p["flaws"], dtype=T.np_dtype), dtype=T.Real, device="cpu")
                wp.copy(thresholds, flaws, dest_offset=int(lo), count=flaws.shape[0])
        thresholds[int(offsets[-1]):].fill_(np.inf)
        self.model = Model(**arrays, materials=c.materials, eos_tables=c.eos_tables, planes=c.planes,
                           flaw_offsets=wp.array(offsets, dtype=wp.int32, device=dev), flaw_thresholds=thresholds,
                           order=upload(wp.empty(n, dtype=wp.int32, device=dev), "gid"),
                           material_names=c.material_names, body_names=c.body_names, dimension=c.dimension,
                           precision=c.precision, gravity=c.gravity)
        tensor = self.config.tensor_damage
        self.states = (State(self.n, c.precision, dev, tensor), State(self.n, c.precision, dev, tensor))
        for name, arr in self.states[0].arrays().items():
            upload(arr, name)
        self.states[1].copy_from(self.states[0])
        lap("arrays")
        stepper = RankStepper(self.model, self.config, h_max=self.h0, launch=c.launch)
        stepper.comm = self.comm
        stepper.signal_rows = self.n_owned
        self.has_flaws = _column(parts, "has_flaws").astype(np.int8)
        if self.config.crack_front:  # the front's flawed neighbours: owned and ghosts (its owner's flaws)
            front_offsets = np.concatenate([[0], np.cumsum(self.has_flaws)]).astype(np.int32)
            stepper.front_flaw_offsets = wp.array(front_offsets, dtype=wp.int32, device=dev)
        stepper.margin = self.margin
        position = self.states[0].position
        stepper.x0 = wp.clone(position[:n_owned]) if x0 is None else wp.array(x0, dtype=position.dtype, device=dev)
        stepper.moved = wp.zeros(1, dtype=self.states[0].density.dtype, device=dev)
        stepper.h_owned = wp.zeros(1, dtype=self.states[0].density.dtype, device=dev)
        stepper.h_cut = h_cut
        self.stepper = stepper
        lap("stepper")
        self.exchanged = exchanged_fields(self.config)
        self.halo = HaloExchange(self.comm, plan, [getattr(self.states[0], f) for f in self.exchanged],
                                 stepper._gather_for)
        lap("exchange")
        self.__dict__.pop("_watchdog", None)
        self.__dict__.pop("_group_sums", None)

    # -- stepping -----------------------------------------------------------------------------
    def steps(self, n: int) -> None:
        """(collective) ``n`` steps: before each the ghosts refreshed (with ``overlap``: during
        the step's first launches, overlap.py), after each the reduced dt; a rebuild where
        particles moved too far. ``exchange_seconds`` sums the host's time in the exchange."""
        import time

        with self._cpu_mode():
            for _ in range(n):
                a, b = self.states
                arrays = [getattr(a, f) for f in self.exchanged]
                self.stepper.probe = b
                t = time.perf_counter()
                if self.overlap:
                    self.halo.start(arrays)
                    self.exchange_seconds += time.perf_counter() - t

                    def finish(arrays=arrays):
                        t = time.perf_counter()
                        self.halo.finish(arrays)
                        self.exchange_seconds += time.perf_counter() - t

                    self.early_gradient_steps += self.stepper.step_overlapped(a, b, self.clock, finish)
                    self.overlapped_steps += 1
                else:
                    self.halo.refresh(arrays)
                    self.exchange_seconds += time.perf_counter() - t
                    self.stepper.step(a, b, self.clock)
                self.states = (b, a)
                if self.stepper.redecompose_due:
                    self.rebuild()
        self.stepper.grow_neighbor_list()

    def reorder(self, step: int) -> None:
        """Permute the owned particles into the cell order of their positions (the one-device
        reorder of ``sph.reorder_interval``: kernels/neighbors/reorder.py) unless done at ``step``
        already; the ghosts keep their slots. Every per-particle array moves with its particle
        (the stepper's ``_permute``: states, optional fields such as the damage tensor, model
        arrays, global ids, flaws), and so do what this rank keeps of its owned slots: the
        positions at the last rebuild, which particles have flaws, and the slots each peer's
        ghosts copy. Local to the rank (no message): the outputs, gathered by global id, are
        unchanged; ``clock.reordered_at`` records the step, so a resumed run reorders on the
        same steps."""
        if int(self.clock.reordered_at.numpy()[0]) == step:
            return
        st, k, n, dev = self.stepper, self.n_owned, self.n, self.const.device
        perm = st._buffer("perm", wp.int32)
        st.grid.build(self.states[0].position)
        wp.launch(st.k_reorder.cell_permutation, dim=n, inputs=[st.grid.cells], outputs=[perm], device=dev)
        cells = perm.numpy()
        owned = cells[cells < k].astype(np.int64)  # the owned slots in cell order
        perm.assign(np.concatenate([owned, np.arange(k, n)]).astype(np.int32))
        st._permute(list(self.states), perm)
        new_slot = np.empty(k, dtype=np.int64)
        new_slot[owned] = np.arange(k)
        plan = self.plan
        plan.owned = plan.owned[owned]
        plan.send = {p: new_slot[idx] for p, idx in plan.send.items()}
        st.x0.assign(st.x0.numpy()[owned])
        self.has_flaws = np.concatenate([self.has_flaws[owned], self.has_flaws[k:]])
        if self.config.crack_front:
            front_offsets = np.concatenate([[0], np.cumsum(self.has_flaws)]).astype(np.int32)
            st.front_flaw_offsets.assign(front_offsets)
        self.halo.moved(plan)
        self.clock.reordered_at.fill_(step)
        st.refresh_neighbor_list()  # the list's indices name the old slots

    def set_stop_time(self, t_stop: float) -> None:
        """As :meth:`Simulation.set_stop_time`, on this rank's clock (every rank's is the same)."""
        c = self.clock.read()
        self.clock.set(t_stop=t_stop, dt=max(min(c["dt_cfl"], t_stop - c["time"]), 0.0))

    # -- readings over the owned particles -----------------------------------------------------
    def _owned_views(self):
        n = self.n_owned
        model = dataclasses.replace(self.model, mass=self.model.mass[:n], material_id=self.model.material_id[:n],
                                    body_id=self.model.body_id[:n])
        s = self.states[0]
        state = SimpleNamespace(**{name: getattr(s, name)[:n] for name in ("position", "velocity", "internal_energy",
                                                                          "damage")})
        return model, state

    def partial_diagnostics(self) -> dict[str, float]:
        """The diagnostics row (sphwarp/output/diagnostics.py) of this rank's owned particles: its
        sums, to be added over the ranks (``max_damage``: the largest)."""
        from sphwarp.output.diagnostics import GroupSums, diagnostics_row

        model, state = self._owned_views()
        if "_group_sums" not in self.__dict__:
            self._group_sums = GroupSums(model)
        self._group_sums.model = model
        return diagnostics_row(model, state, self.clock, self._group_sums)

    @property
    def watchdog(self):
        """The watchdog (sphwarp/run/watchdog.py) of this rank's owned particles, with the run's baseline."""
        if "_watchdog" not in self.__dict__:
            self._watchdog = _rank_watchdog(self)
        return self._watchdog

    def check(self, c: dict, force: bool) -> object:
        """The watchdog's diagnosis of this rank's owned particles at clock ``c``, or None."""
        return self.watchdog.check(c, force=force)

    def overlaps(self) -> list | None:
        """(collective) On rank 0, every rank's bodies overlapping at the start among its owned
        particles (sphwarp/run/watchdog.py ``overlap_pairs``, their neighbours its local particles,
        named by global id)."""
        from sphwarp.run.watchdog import overlap_pairs

        return self.comm.gather(overlap_pairs(_WatchedRank(self), rows=self.n_owned, ids=self.model.order.numpy()))

    def gather_outputs(self, kind: str, names) -> list | None:
        """(collective) On rank 0, every rank's (gids, {name: values of its owned particles}):
        ``kind`` "fields" gives :meth:`Simulation.fields` of ``names`` (the snapshots' fields: the
        carried stress, the derived ones), "field" :meth:`Simulation.field` of each name (the
        state's raw values), computed by the one-device code on this rank's particles."""
        view = _RankOutputs(self)
        n = self.n_owned
        values = Simulation.fields(view, names) if kind == "fields" else {k: Simulation.field(view, k) for k in names}
        gids = self.model.order.numpy()[:n].astype(np.int64)
        out = {name: v[:n] for name, v in values.items()}
        if "particle_id" in out:
            out["particle_id"] = gids.astype(np.int32)
        return self.comm.gather((gids, out))


class _Resident:
    """A rank's owned particles where they are, in its device arrays (a rebuild's source): on the
    host only what a rebuild reads of every particle (:attr:`host`: global ids, positions, flaw
    counts, which have flaws); the rest gathered on the device, for the rows that travel
    (:meth:`take`) and into the new arrays (:class:`_Slots`)."""

    def __init__(self, engine: RankEngine):
        m, s, n = engine.model, engine.states[0], engine.n_owned
        self.device, self.np_real = engine.const.device, engine.const.types.np_dtype
        self.arrays = {"gid": m.order, **{name: getattr(m, name) for name in particle_rows.MODEL_ROWS}, **s.arrays()}
        self.offsets, self.thresholds = m.flaw_offsets, m.flaw_thresholds
        self.gather, self.k_reorder = engine.stepper._gather_for, engine.stepper.k_reorder
        count = np.diff(m.flaw_offsets[:n + 1].numpy().astype(np.int64))
        self.host = {"gid": m.order[:n].numpy().astype(np.int64), "position": s.position[:n].numpy(),
                     "flaw_count": count, "has_flaws": (count > 0).astype(np.int8)}

    def source(self, name: str) -> wp.array:
        """The device array of column ``name`` (rows.py; ``gid``: the model's ``order``)."""
        return self.arrays[name]

    def take(self, idx: np.ndarray, flaws: bool = True) -> dict:
        """Rows (rows.py) of the owned slots ``idx``, on the host; without ``flaws``, none (ghosts)."""
        k = idx.size
        out = {name: col[idx] for name, col in self.host.items()}
        index = wp.array(idx.astype(np.int32), dtype=wp.int32, device=self.device)
        for name, arr in self.arrays.items():
            if name not in out:
                tmp = wp.empty(k, dtype=arr.dtype, device=self.device)
                if k:
                    wp.launch(self.gather(arr.dtype), dim=k, inputs=[arr, index], outputs=[tmp], device=self.device)
                out[name] = tmp.numpy()
        if flaws:
            flaws_out = wp.empty(int(out["flaw_count"].sum()), dtype=self.thresholds.dtype, device=self.device)
            self._flaws(index, out["flaw_count"], flaws_out)
            out["flaws"] = flaws_out.numpy()
        else:
            out["flaw_count"] = np.zeros(k, dtype=np.int64)
            out["flaws"] = np.empty(0, dtype=self.np_real)
        return out

    def _flaws(self, index: wp.array, count: np.ndarray, out: wp.array) -> None:
        """The flaws of the slots ``index`` (``count`` each), one particle's after another, into ``out``."""
        if int(count.sum()):
            starts = np.concatenate([[0], np.cumsum(count)[:-1]]).astype(np.int32)
            wp.launch(self.k_reorder.gather_flaws, dim=index.shape[0],
                      inputs=[self.offsets, self.thresholds, index, wp.array(starts, dtype=wp.int32, device=self.device)],
                      outputs=[out], device=self.device)


class _Slots:
    """Owned slots ``idx`` of a :class:`_Resident`: a part of a rebuild's particles that stays
    on the device (its rows gathered there into the new arrays)."""

    def __init__(self, resident: _Resident, idx: np.ndarray):
        self.resident, self.idx = resident, np.asarray(idx, dtype=np.int64)
        self._index = None

    def device_index(self) -> wp.array:
        if self._index is None:
            self._index = wp.array(self.idx.astype(np.int32), dtype=wp.int32, device=self.resident.device)
        return self._index

    def column(self, name: str) -> np.ndarray:
        return self.resident.host[name][self.idx]

    def take(self, sel: np.ndarray, flaws: bool = True) -> dict:
        return self.resident.take(self.idx[sel], flaws)

    def flaws_into(self, out: wp.array) -> None:
        """The slots' flaws, one particle's after another, from the start of ``out``."""
        self.resident._flaws(self.device_index(), self.column("flaw_count"), out)


def _size(part) -> int:
    """The particles of a part of a rebuild's particles: host rows (rows.py) or :class:`_Slots`."""
    return part.idx.size if isinstance(part, _Slots) else particle_rows.size(part)


def _column(parts: list, name: str) -> np.ndarray:
    """A host column (``gid``, ``position``, ``flaw_count`` or ``has_flaws``) of the parts, one after the other."""
    return np.concatenate([p.column(name) if isinstance(p, _Slots) else p[name] for p in parts])


def _split(parts: list, idx: np.ndarray, keep_empty: bool = False):
    """(part, its rows of ``idx``) for every part that holds some of the ascending rows ``idx``
    of the parts one after the other (``keep_empty``: for every part)."""
    lo = 0
    for p in parts:
        k = _size(p)
        sel = idx[(idx >= lo) & (idx < lo + k)] - lo
        lo += k
        if sel.size or keep_empty:
            yield p, sel


def _take(parts: list, idx: np.ndarray, flaws: bool = True) -> dict | None:
    """Host rows (rows.py) of the ascending rows ``idx`` of the parts (None if none); without ``flaws``, no flaws."""
    pieces = [p.take(sel, flaws) if isinstance(p, _Slots) else particle_rows.take(p, sel, flaws)
              for p, sel in _split(parts, idx)]
    return None if not pieces else pieces[0] if len(pieces) == 1 else particle_rows.concat(pieces)


def _select(parts: list, idx: np.ndarray, keep_empty: bool = False) -> list:
    """The parts holding the ascending rows ``idx`` of the parts (slots stay slots); with
    ``keep_empty``, every part, empty ones included."""
    return [_Slots(p.resident, p.idx[sel]) if isinstance(p, _Slots) else particle_rows.take(p, sel)
            for p, sel in _split(parts, idx, keep_empty)]


class _RankOutputs:
    """A rank's particles as the one-device Simulation's output methods (``fields``, ``field``)
    read them: its local arrays (owned, then ghosts) in their slot order."""

    carried_stress, _particle_field = Simulation.carried_stress, Simulation._particle_field

    def __init__(self, engine: RankEngine):
        self.stepper, self.state, self.model = engine.stepper, engine.states[0], engine.model
        self.n_particles, self.device, self.stepper_types = engine.n, engine.const.device, engine.const.types

    def to_particle_order(self, values: np.ndarray) -> np.ndarray:
        return values


class _WatchedRank:
    """A rank's particles as the watchdog reads a simulation: the local arrays (owned, then
    ghosts) with ``n_particles`` the owned count, so that only owned particles are checked, and
    their global ids as the slot order (a diagnosis names the scenario's particles)."""

    def __init__(self, engine: RankEngine):
        self.engine = engine
        self.scenario = engine.scenario
        self.precision = engine.const.precision
        self.dimension = engine.const.dimension
        self.device = engine.const.device
        self.materials = engine.facts.materials
        self.stepper_types = engine.const.types

    n_particles = property(lambda self: self.engine.n_owned)
    stepper = property(lambda self: self.engine.stepper)
    model = property(lambda self: self.engine.model)
    clock = property(lambda self: self.engine.clock)
    state = property(lambda self: self.engine.states[0])
    _states = property(lambda self: self.engine.states)

    def slot_order(self) -> np.ndarray:
        return self.engine.model.order.numpy()


def _rank_watchdog(engine: RankEngine):
    """The one-device watchdog over a rank's owned particles (:class:`_WatchedRank`), whose
    neighbour count runs over all its particles: the cell list's threads reach every local
    particle, and a ghost has at most the neighbours its owner has (those of the outer layer
    fewer), so the largest count over the ranks is the one-device run's."""
    from sphwarp.run.watchdog import Watchdog

    class RankWatchdog(Watchdog):
        def max_neighbours(self) -> int | None:
            st, s = self.sim.stepper, self.sim.state
            n = s.position.shape[0]
            if self.neighbours.shape[0] != n:
                self.neighbours = wp.zeros(n, dtype=wp.int32, device=self.sim.device)
            st.build_neighbor_grid(s.position)
            self.neighbours_max.zero_()
            wp.launch(self.K.neighbour_count, dim=n, inputs=[st.grid.cells, s.position, s.smoothing_length,
                                                              self.sim.clock.h_max],
                      outputs=[self.neighbours, self.neighbours_max], device=self.sim.device)
            return int(self.neighbours_max.numpy()[0])

    return RankWatchdog(_WatchedRank(engine), baseline=engine.facts.baseline)
