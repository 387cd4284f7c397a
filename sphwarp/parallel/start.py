"""The start of a decomposed run without the whole run on one rank.

Every rank counts the scenario's particles chunk by chunk (sphwarp/setup/build.py ``layout``: the
lattice of each body made a chunk of slabs at a time and let go, what the whole run is: the counts,
the box, the largest h), then makes only its block of the particle order (``block_particles``:
the chunks that hold it, the same values to the bit), the velocity constraints of its block
(``boundaries``) and its block's flaws (``seed_flaws`` with ``keep``), and keeps them as
particle rows (rows.py), so that its host peak follows its share of the run, not the run
(docs/architecture.md, "Domain decomposition", gives the sizes); the collective cut by count,
the migration and the ghosts follow (engine.py ``start``), then the initial evaluation of the
rates and the first time step, over the ranks (engine.py ``initialize``). The flaws are the
one-rank run's: they are drawn for the whole run, in the one-rank order, from the scenario's
seed on every rank (one PCG64 stream over all the particles of a body: Benz & Asphaug's rule
deals the flaws to particles drawn at random), in bounded chunks of the same stream
(sphwarp/setup/flaws.py ``CHUNK``), and each rank keeps its particles' ones.

Rank 0 holds a :class:`WholeRun`: the run as the run loop and the output read it (scenario,
configuration, materials, launch settings, names, clock), no particle. A resume on as many ranks
as wrote the checkpoint reads the manifest only (:meth:`WholeRun.from_manifest`); each rank then
reads its own file (parallel/checkpoint.py ``load_part``).
"""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np

from sphwarp.simulation import Simulation


@dataclasses.dataclass
class HostSetup:
    """The particles ``keep`` = (lo, hi) of a scenario's particle order as host columns (build.py
    ``particles``' columns: ``x``, ``v``, ``m``, ``h``, ``rho``, ``e``, ``mat``, ``body``, ``dx``,
    ``alpha``, of those particles only), their velocity constraints (``mask``, ``prescribed``:
    (hi - lo, 3)), their flaws (build.py ``seed_flaws``: offsets of hi - lo + 1), the bodies'
    artificial-stress lattice weights (``art``), the materials and the step configuration of the
    whole run; ``n`` the whole run's particles, ``h_max`` its largest initial h (m)."""

    data: dict
    mask: np.ndarray
    prescribed: np.ndarray
    keep: tuple[int, int]
    flaws: object
    art: np.ndarray
    materials: list
    config: object
    h_max: float
    n: int


def host_setup(scenario, device, share: tuple[int, int] | None = None) -> HostSetup:
    """The particles of the :func:`block` of ``share`` = (rank, ranks) of ``scenario`` on the host
    (None: of no particle; (0, 1): all), as build.py makes them, and the whole run's facts
    (``device``: where the lattice weights of the artificial stress are evaluated). Whether the
    run has damage comes from the bodies (a brittle body's particles all get flaws), not from
    the kept flaws."""
    from sphwarp.setup import build

    lay = build.layout(scenario)
    keep = (0, 0) if share is None else block(lay.n, *share)
    data = build.block_particles(scenario, keep, lay)
    mask, prescribed, _ = build.boundaries(scenario, data, check=False)
    flaws = build.seed_flaws(scenario, lay.counts, keep)
    resolved = scenario.materials_resolved()
    damage = any(resolved[b.material].weibull_k > 0.0 for b in scenario.bodies)
    materials = build.run_materials(scenario)
    return HostSetup(data=data, mask=mask, prescribed=prescribed, keep=keep, flaws=flaws,
                     art=build.art_offsets(scenario, device), materials=materials,
                     config=build.run_config(scenario, materials, damage, lay.extent), h_max=lay.h_max, n=lay.n)


def block(n: int, rank: int, size: int) -> tuple[int, int]:
    """The particles [lo, hi) of the particle order that ``rank`` of ``size`` starts with."""
    return (n * rank) // size, (n * (rank + 1)) // size


def block_rows(setup: HostSetup, precision: str) -> dict:
    """The particles ``setup.keep`` as particle rows (rows.py) in ``precision``: the model's
    columns and the initial state (build.py ``build``'s values: the state's defaults elsewhere),
    with their flaws."""
    from sphwarp.kernels.device.types import real_types
    from sphwarp.stepping.state import State

    fdt = real_types(precision).np_dtype
    lo, hi = setup.keep
    d = setup.data
    rows = {"gid": np.arange(lo, hi, dtype=np.int64), "mass": d["m"].astype(fdt),
            "material_id": d["mat"].astype(np.int32), "body_id": d["body"].astype(np.int32),
            "spacing": d["dx"].astype(fdt), "art_offset": setup.art.astype(fdt)[d["body"]],
            "constraint_mask": setup.mask.astype(fdt), "constraint_velocity": setup.prescribed.astype(fdt)}
    state = State(hi - lo, precision, "cpu", damage_tensor=setup.config.tensor_damage)
    initial = {"position": "x", "velocity": "v", "density": "rho", "internal_energy": "e", "smoothing_length": "h",
               "distension": "alpha"}
    for name, arr in state.arrays().items():
        rows[name] = d[initial[name]].astype(fdt) if name in initial else arr.numpy()
    rows["flaw_count"] = np.diff(setup.flaws.offsets).astype(np.int64)
    rows["flaws"] = setup.flaws.thresholds.astype(fdt)
    rows["has_flaws"] = (rows["flaw_count"] > 0).astype(np.int8)
    return rows


def own_rows(scenario, device, rank: int, size: int) -> dict:
    """This rank's first particles (:func:`block_rows` of its :func:`block`), the rest let go."""
    return block_rows(host_setup(scenario, device, (rank, size)), scenario.simulation.precision)


def refuse_single_device_models(scenario) -> None:
    """A decomposed run of a scenario with a model that runs on one device only is the scenario's
    error, naming the key: the nonlocal damage (``nonlocal_radius``) averages over a radius the
    ranks' halo layers do not hold, with the neighbours' flaws, which ghosts do not carry."""
    from sphwarp.setup.scenario import input_error

    resolved = scenario.materials_resolved()
    for body in scenario.bodies:
        mat = resolved[body.material]
        if mat.weibull_k > 0.0 and mat.nonlocal_radius > 0.0:
            raise input_error(scenario, f"materials.{body.material}.nonlocal_radius",
                              "nonlocal_radius runs on one device: a decomposed run (MPI ranks) does not hold the "
                              "neighbours within it; run this scenario without --ranks / mpiexec")


class WholeRun(Simulation):
    """Rank 0's whole run of a decomposed start, without particles: what the run loop, the output
    and the CLI read of a :class:`~sphwarp.simulation.Simulation` besides its particles
    (scenario with the launch settings, ``config``, ``materials``, ``launch``, ``device``,
    ``initial_h_max`` (m), the names in ``model``, ``clock``, ``run_state``, ``checkpoint_info``,
    the output times and units). ``watchdog.baseline`` is the resumed run's, or set once the
    ranks have computed it (engine.py ``initialize``). ``start_rows``: rank 0's own first
    particles of a fresh start (the block ``own_block`` = (rank, ranks) names; None on a resume)."""

    def __init__(self, scenario, device=None, own_block: tuple[int, int] | None = None):
        from sphwarp.kernels.device.types import real_types
        from sphwarp.setup.resources import resolve_device
        from sphwarp.stepping.cpu_mode import SubnormalFlush
        from sphwarp.stepping.launch import LaunchSettings
        from sphwarp.stepping.runtime import init_warp
        from sphwarp.stepping.state import Clock

        refuse_single_device_models(scenario)
        init_warp(device)
        self.device = resolve_device(device)
        sim = scenario.simulation
        self.dimension, self.precision = sim.dimension, sim.precision
        self.launch = LaunchSettings.resolve(self.device, self.precision, scenario.device)
        self.scenario = scenario.with_device(self.launch.record(self.device))
        setup = host_setup(self.scenario, self.device, own_block)
        self.materials, self.config, self.initial_h_max = setup.materials, setup.config, setup.h_max
        self.stepper_types = real_types(self.precision)
        self.model = SimpleNamespace(n_particles=setup.n, material_names=self.scenario.material_names(),
                                     body_names=[b.name for b in self.scenario.bodies], dimension=self.dimension,
                                     precision=self.precision, gravity=tuple(float(c) for c in sim.gravity))
        self.state = self._states = self.stepper = self._graphs = self.flaws = None
        self.clock = Clock(self.precision, self.device, h_max=setup.h_max)
        self.clock.set(t_stop=sim.t_end)
        self._subnormals = SubnormalFlush(self.device)
        self.watchdog = SimpleNamespace(baseline=None)
        self.run_state = None
        self.checkpoint_info: dict = {}
        self.start_rows = None if own_block is None else block_rows(setup, self.precision)

    @classmethod
    def from_manifest(cls, path, device=None) -> "WholeRun":
        """The run of a decomposed run's checkpoint manifest ``path`` (no rank file read): its
        scenario, clock, bookkeeping and watchdog baseline."""
        from sphwarp.run import checkpoint as checkpoints
        from sphwarp.run.loop import RunRecord

        data = checkpoints.read_checkpoint(path, particles=False)
        whole = cls(checkpoints.stored_scenario(data, path), device)
        if whole.n_particles != data["attrs"].get("n_particles"):
            raise checkpoints.CheckpointError(f"{path}: the scenario gives {whole.n_particles} particles, the "
                                              f"checkpoint holds {data['attrs'].get('n_particles')}")
        for name, value in data["clock"].items():
            getattr(whole.clock, name).assign(value)
        whole.run_state = RunRecord.from_dict(dict(data.get("run", {})))
        if not whole.run_state.watchdog:
            raise checkpoints.CheckpointError(f"{path} holds no watchdog baseline (an older sphwarp wrote it): resume "
                                              "it on another number of ranks")
        whole.watchdog.baseline = dict(whole.run_state.watchdog)
        whole.checkpoint_info = data["attrs"]
        return whole
