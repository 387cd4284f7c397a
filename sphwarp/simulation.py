"""The Python API: build a simulation from a scenario, step or run it, read fields, write output.

    >>> from sphwarp import Simulation
    >>> sim = Simulation.from_file("scenarios/sod_shock_tube.toml", device="cpu")
    >>> sim.run()                       # to simulation.t_end
    >>> rho = sim.field("density")      # NumPy array, one value per particle

The CLI (sphwarp/cli.py) is a thin layer over this class.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import warp as wp

from sphwarp import geometry
from sphwarp.kernels import boundary as boundary_kernels
from sphwarp.materials import material_params
from sphwarp.scenario import Scenario, load_scenario, scenario_from_dict
from sphwarp.state import STATE_FIELDS, Clock, Model, State
from sphwarp.stepper import Stepper, StepperConfig

#: Fields written to every snapshot (name -> attribute of State or Model).
SNAPSHOT_FIELDS = ["density", "pressure", "velocity", "internal_energy", "sound_speed", "smoothing_length",
                   "mass", "material_id", "body_id", "deviatoric_stress", "damage", "plastic_strain"]


class SimulationError(RuntimeError):
    """A run that cannot go on (unstable, NaN); the message says why and where."""


def default_device() -> str:
    """"cuda" when a CUDA device is present, else "cpu"."""
    wp.init()
    return "cuda:0" if wp.get_cuda_device_count() > 0 else "cpu"


class Simulation:
    """One SPH run on one device.

    Args:
        scenario: a validated :class:`~sphwarp.scenario.Scenario`.
        device: "cpu", "cuda" or "cuda:N"; default CUDA when present, else CPU.
    """

    def __init__(self, scenario: Scenario, device: str | None = None):
        wp.init()
        self.scenario = scenario
        self.device = wp.get_device(device or default_device())
        sim, sph = scenario.simulation, scenario.sph
        self.dimension = sim.dimension
        self.precision = sim.precision
        self._build_particles()
        solid = any(m.shear_modulus > 0.0 for m in self.materials)
        self.config = StepperConfig(
            dimension=sim.dimension, kernel=sph.kernel, density=sph.density, adaptive_h=sph.adaptive_h,
            h_factor=sph.h_factor, av_alpha=sph.alpha, av_beta=sph.beta, cfl=sim.cfl, grid_cells=sph.grid_cells,
            strength=solid, gradient_correction=sph.gradient_correction,
            artificial_stress=sph.artificial_stress if solid else 0.0,
            artificial_stress_exponent=sph.artificial_stress_exponent)
        self.stepper = Stepper(self.model, self.config, h_max=self._h_max0)
        self.clock = Clock(self.precision, self.device)
        self._states = (self.state, State(self.n_particles, self.precision, self.device))
        self.clock.set(t_stop=sim.t_end)
        self.stepper.initialize(self.state, self.clock)
        if sim.dt_initial is not None:
            self.clock.set(dt=sim.dt_initial, dt_cfl=sim.dt_initial)
        self._check_first_step()

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path: str | os.PathLike, overrides: Sequence[str] = (), device: str | None = None):
        return cls(load_scenario(path, overrides), device=device)

    @classmethod
    def from_dict(cls, data: dict, overrides: Sequence[str] = (), device: str | None = None):
        return cls(scenario_from_dict(data, overrides=overrides), device=device)

    def _build_particles(self) -> None:
        sc = self.scenario
        d = self.dimension
        materials = sc.materials_resolved()
        names = sc.material_names()
        self.materials = [materials[n] for n in names]
        cols: dict[str, list[np.ndarray]] = {k: [] for k in ("x", "v", "m", "h", "rho", "e", "mat", "body", "dx")}
        for b, body in enumerate(sc.bodies):
            mat = materials[body.material]
            x = geometry.fill_shape(body.shape, body.dx, d, body.lattice)
            if len(x) == 0:
                raise SimulationError(f"body {body.name!r} holds no particle: its shape is smaller than dx = {body.dx}")
            n = len(x)
            rho = body.density if body.density is not None else mat.rho0
            cols["x"].append(x)
            cols["v"].append(geometry.initial_velocity(body.velocity, x))
            cols["m"].append(np.full(n, rho * geometry.particle_volume(body.dx, d, body.lattice)))
            cols["h"].append(np.full(n, sc.sph.h_factor * body.dx))
            cols["rho"].append(np.full(n, rho))
            cols["e"].append(np.full(n, body.internal_energy))
            cols["mat"].append(np.full(n, names.index(body.material), dtype=np.int32))
            cols["body"].append(np.full(n, b, dtype=np.int32))
            cols["dx"].append(np.full(n, body.dx))
        data = {k: np.concatenate(v) for k, v in cols.items()}
        mask, prescribed, planes = self._boundaries(data)
        dev, prec = self.device, self.precision
        T = self.stepper_types = __import__("sphwarp.kernels.types", fromlist=["real_types"]).real_types(prec)
        fdt = T.np_dtype
        self.model = Model(
            mass=wp.array(data["m"].astype(fdt), dtype=T.Real, device=dev),
            material_id=wp.array(data["mat"], dtype=wp.int32, device=dev),
            body_id=wp.array(data["body"], dtype=wp.int32, device=dev),
            materials=wp.array([material_params(m, prec) for m in self.materials], dtype=T.MaterialParams,
                               device=dev),
            spacing=wp.array(data["dx"].astype(fdt), dtype=T.Real, device=dev),
            constraint_mask=wp.array(mask.astype(fdt), dtype=T.vec3, device=dev),
            constraint_velocity=wp.array(prescribed.astype(fdt), dtype=T.vec3, device=dev),
            planes=wp.array(planes, dtype=boundary_kernels.build(prec).Plane, device=dev),
            material_names=names, body_names=[b.name for b in sc.bodies], dimension=self.dimension, precision=prec)
        state = State(len(data["m"]), prec, dev)
        state.position.assign(data["x"].astype(fdt))
        state.velocity.assign(data["v"].astype(fdt))
        state.density.assign(data["rho"].astype(fdt))
        state.internal_energy.assign(data["e"].astype(fdt))
        state.smoothing_length.assign(data["h"].astype(fdt))
        self.state = state
        self._h_max0 = float(data["h"].max())

    def _boundaries(self, data: dict) -> tuple[np.ndarray, np.ndarray, list]:
        """Per-particle velocity constraints and the mirror planes of the scenario's boundaries."""
        from sphwarp.scenario import VelocityBoundary

        n = len(data["m"])
        mask = np.zeros((n, 3))
        prescribed = np.zeros((n, 3))
        planes = []
        Plane = boundary_kernels.build(self.precision).Plane
        names = [b.name for b in self.scenario.bodies]
        for k, b in enumerate(self.scenario.boundaries):
            if isinstance(b, VelocityBoundary):
                sel = data["body"] == names.index(b.body)
                if b.region is not None:
                    lo, hi = np.asarray(b.region.min), np.asarray(b.region.max)
                    d = self.dimension
                    sel &= np.all((data["x"][:, :d] >= lo[:d]) & (data["x"][:, :d] <= hi[:d]), axis=1)
                if not sel.any():
                    raise SimulationError(f"boundaries.{k} selects no particle of body {b.body!r}")
                for c in b.components:
                    a = "xyz".index(c)
                    mask[sel, a] = 1.0
                    prescribed[sel, a] = b.velocity[a]
            else:
                p = Plane()
                p.normal = b.normal
                p.offset = float(np.dot(b.normal, b.point))
                p.friction = b.friction
                planes.append(p)
        return mask, prescribed, planes

    def _check_first_step(self) -> None:
        c = self.clock.read()
        if not (c["dt"] > 0.0 and math.isfinite(c["dt"])):
            raise SimulationError(
                f"the initial time step is {c['dt']!r}: check that every material has a positive sound speed "
                "(an ideal gas needs internal_energy > 0) and that bodies do not start overlapping")

    # -- properties -----------------------------------------------------------------------------
    @property
    def n_particles(self) -> int:
        return self.model.n_particles

    @property
    def time(self) -> float:
        return float(self.clock.time.numpy()[0])

    @property
    def step_count(self) -> int:
        return int(self.clock.step.numpy()[0])

    @property
    def dt(self) -> float:
        return float(self.clock.dt.numpy()[0])

    # -- stepping -------------------------------------------------------------------------------
    def set_stop_time(self, t_stop: float) -> None:
        """Steps are clipped to land on ``t_stop`` exactly and do nothing once there."""
        c = self.clock.read()
        self.clock.set(t_stop=t_stop, dt=max(min(c["dt_cfl"], t_stop - c["time"]), 0.0))

    def step(self, n: int = 1) -> None:
        """Take ``n`` steps (no host synchronisation in between)."""
        for _ in range(n):
            a, b = self._states
            self.stepper.step(a, b, self.clock)
            self._states = (b, a)
        self.state = self._states[0]

    def advance_to(self, t_stop: float, chunk: int = 10, on_chunk: Callable[[dict], None] | None = None,
                   max_steps: int | None = None) -> None:
        """Step until the simulated time reaches ``t_stop`` exactly, reading the clock every
        ``chunk`` steps (or sooner, when fewer steps are expected to remain)."""
        self.set_stop_time(t_stop)
        while True:
            c = self.clock.read()
            self._watchdog(c)
            if c["time"] >= t_stop or (max_steps is not None and c["step"] >= max_steps):
                return
            remaining = math.ceil((t_stop - c["time"]) / max(c["dt_cfl"], 1e-300)) + 1
            n = max(1, min(chunk, remaining))
            if max_steps is not None:
                n = max(1, min(n, max_steps - c["step"]))
            self.step(n)
            if on_chunk is not None:
                on_chunk(self.clock.read())

    def _watchdog(self, c: dict) -> None:
        dt = c["dt_cfl"]
        if not math.isfinite(dt) or not math.isfinite(c["time"]):
            raise SimulationError(f"the time step became {dt!r} at t = {c['time']:.6g} s, step {c['step']}: "
                                  "a field went NaN or Inf (try a smaller simulation.cfl)")
        if dt <= 0.0 or (c["time"] > 0 and dt < 1e-9 * c["time"] and dt < 1e-12):
            raise SimulationError(f"the time step collapsed to {dt:.3g} s at t = {c['time']:.6g} s, step "
                                  f"{c['step']}: particles are interpenetrating or a field blew up "
                                  "(try a smaller simulation.cfl or more artificial viscosity)")

    # -- reading --------------------------------------------------------------------------------
    def field(self, name: str) -> np.ndarray:
        """A copy of a field as a NumPy array: any name of ``state.STATE_FIELDS``, or
        ``mass``, ``material_id``, ``body_id``. Vectors are (N, 3), tensors (N, 3, 3)."""
        if name in ("pressure", "sound_speed"):
            self.stepper.update_derived(self.state)
        if name in STATE_FIELDS:
            return getattr(self.state, name).numpy().copy()
        if name in ("mass", "material_id", "body_id"):
            return getattr(self.model, name).numpy().copy()
        raise KeyError(f"unknown field {name!r}; known: {', '.join([*STATE_FIELDS, 'mass', 'material_id', 'body_id'])}")

    def fields(self, names: Sequence[str] = SNAPSHOT_FIELDS) -> dict[str, np.ndarray]:
        self.stepper.update_derived(self.state)
        out = {}
        for n in names:
            out[n] = (getattr(self.state, n) if n in STATE_FIELDS else getattr(self.model, n)).numpy().copy()
        return out

    def diagnostics(self) -> dict[str, float]:
        """Energies (J, or J per unit depth/area in 2D/1D), momentum (kg m/s) and the clock."""
        c = self.clock.read()
        m = self.model.mass.numpy().astype(np.float64)
        v = self.state.velocity.numpy().astype(np.float64)
        e = self.state.internal_energy.numpy().astype(np.float64)
        ke = 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v)))
        ie = float(np.sum(m * e))
        mom = (m[:, None] * v).sum(axis=0)
        dmg = self.state.damage.numpy()
        return {"time": c["time"], "step": c["step"], "dt": c["dt_cfl"], "kinetic_energy": ke,
                "internal_energy": ie, "total_energy": ke + ie, "momentum_x": float(mom[0]),
                "momentum_y": float(mom[1]), "momentum_z": float(mom[2]),
                "max_damage": float(dmg.max()) if len(dmg) else 0.0}

    # -- running --------------------------------------------------------------------------------
    def run(self, out_dir: str | os.PathLike | None = None, progress: bool | None = None,
            overwrite: bool = False, observers: Sequence["Observer"] = ()) -> Path | None:
        """Run to ``simulation.t_end``. With ``out_dir``, write the output folder (see
        sphwarp/output/folder.py); returns its path. ``observers`` (e.g. the rerun viewer) are
        called at the start, after every chunk of steps, at every output time and at the end."""
        from sphwarp.output.folder import OutputFolder
        from sphwarp.progress import Progress

        sim = self.scenario.simulation
        folder = OutputFolder.create(out_dir, self.scenario, overwrite=overwrite) if out_dir is not None else None
        bar = Progress(sim.t_end, enabled=progress)
        observers = list(observers)
        k = sim.diagnostics_interval
        last_diag_step = self.step_count

        def diagnose() -> dict:
            nonlocal last_diag_step
            d = self.diagnostics()
            last_diag_step = d["step"]
            if folder is not None:
                folder.write_diagnostics(d)
            return d

        def output() -> None:
            if folder is not None:
                folder.write_snapshot(self.time, self.field("position"), self.fields())
            for o in observers:
                o.on_output(self)

        def on_chunk(c: dict) -> None:
            d = diagnose() if c["step"] - last_diag_step >= k else None
            bar.update(c, d)
            for o in observers:
                o.on_chunk(self, c, d)

        try:
            for o in observers:
                o.on_start(self)
            d0 = diagnose()
            bar.update(self.clock.read(), d0)
            output()
            for t_out in self.output_times():
                if t_out <= self.time:
                    continue
                self.advance_to(t_out, chunk=k, on_chunk=on_chunk, max_steps=sim.max_steps)
                if self.step_count != last_diag_step:
                    diagnose()
                output()
                if sim.max_steps is not None and self.step_count >= sim.max_steps:
                    break
        finally:
            bar.close()
            for o in observers:
                o.on_end(self)
            if folder is not None:
                folder.close()
        return folder.path if folder is not None else None

    def output_times(self) -> list[float]:
        """Output times from the start: every ``output_interval``, and ``t_end`` itself."""
        sim = self.scenario.simulation
        n = int(math.floor(sim.t_end / sim.output_interval * (1 + 1e-12)))
        times = [(i + 1) * sim.output_interval for i in range(n)]
        if not times or times[-1] < sim.t_end * (1 - 1e-12):
            times.append(sim.t_end)
        times[-1] = sim.t_end
        return times


class Observer:
    """Something that watches a run (viewer, checkpointer). Override what you need."""

    def on_start(self, sim: Simulation) -> None: ...

    def on_chunk(self, sim: Simulation, clock: dict, diagnostics: dict | None) -> None: ...

    def on_output(self, sim: Simulation) -> None: ...

    def on_end(self, sim: Simulation) -> None: ...
