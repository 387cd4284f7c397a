"""From a validated scenario to what a run is made of: the Model (constant per-particle data), the
initial State, the step configuration, the flaws, the boundaries and the artificial-stress
lattice weights.

    >>> built = build(scenario, device)      # a Setup: model, state, config, materials, flaws, h_max
    >>> stepper = Stepper(built.model, built.config, h_max=built.h_max)

The step configuration (:class:`~sphwarp.stepping.stepper.StepperConfig`) takes the scenario's own
names: a field of the ``[sph]`` or ``[simulation]`` table of the same name is copied as it is; only
the fields that no table holds (strength, damage: from the materials; the particles' box) and the
unset default of dt_max (none) are derived here. How the kernels are launched, the cell size too,
is not the step configuration's but a launch setting (sphwarp/stepping/launch.py).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import warp as wp

from sphwarp.errors import SimulationError
from sphwarp.kernels.device.types import KERNEL_TYPES, real_types
from sphwarp.kernels.physics import artificial_stress as artificial_stress_kernels
from sphwarp.kernels.physics import boundary as boundary_kernels
from sphwarp.kernels.physics.eos import tabulated
from sphwarp.setup import flaws as flaw_seeding
from sphwarp.setup import geometry, resources
from sphwarp.setup.materials import Material, material_params
from sphwarp.setup.scenario import Scenario, VelocityBoundary, input_error
from sphwarp.stepping.state import Model, State
from sphwarp.stepping.stepper import StepperConfig


@dataclasses.dataclass
class Setup:
    """What :func:`build` makes of a scenario.

    Attributes:
        model: the constant per-particle data (:class:`~sphwarp.stepping.state.Model`).
        state: the initial state (positions, velocities, density, energy, h; rates zero).
        config: the step configuration.
        materials: the resolved materials in material-id order.
        flaws: the Weibull flaws of all particles (sphwarp/setup/flaws.py).
        h_max: the largest initial smoothing length (m): sizes the cells of the neighbour search.
        extent: the particles' bounding box at the start (m, per axis).
    """

    model: Model
    state: State
    config: StepperConfig
    materials: list[Material]
    flaws: flaw_seeding.Flaws
    h_max: float
    extent: tuple[float, float, float]


def build(scenario: Scenario, device) -> Setup:
    """Particles, materials, flaws and boundaries of ``scenario`` on ``device``, and the step configuration.

    Raises :class:`~sphwarp.errors.InputError` before anything is allocated when the particles
    cannot fit the host's or the device's memory (sphwarp/setup/resources.py), and
    :class:`~sphwarp.setup.scenario.ScenarioError` naming the key for a mesh that is not one, a
    body that holds no particle or a boundary that selects none."""
    device = wp.get_device(device)
    resources.check_memory(scenario, device)
    d, prec = scenario.simulation.dimension, scenario.simulation.precision
    data, materials, names = particles(scenario)
    mask, prescribed, planes = boundaries(scenario, data)
    flaw_set = seed_flaws(scenario, np.bincount(data["body"], minlength=len(scenario.bodies)))
    T = real_types(prec)
    fdt = T.np_dtype
    model = Model(
        mass=wp.array(data["m"].astype(fdt), dtype=T.Real, device=device),
        material_id=wp.array(data["mat"], dtype=wp.int32, device=device),
        body_id=wp.array(data["body"], dtype=wp.int32, device=device),
        materials=wp.array([material_params(m, prec) for m in materials], dtype=T.MaterialParams, device=device),
        eos_tables=eos_tables(scenario, materials, prec, device),
        spacing=wp.array(data["dx"].astype(fdt), dtype=T.Real, device=device),
        art_offset=wp.array(art_offsets(scenario, device).astype(fdt)[data["body"]], dtype=T.Real, device=device),
        constraint_mask=wp.array(mask.astype(fdt), dtype=T.vec3, device=device),
        constraint_velocity=wp.array(prescribed.astype(fdt), dtype=T.vec3, device=device),
        planes=wp.array(planes, dtype=boundary_kernels.build(prec).Plane, device=device),
        flaw_offsets=wp.array(flaw_set.offsets.astype(np.int32), dtype=wp.int32, device=device),
        flaw_thresholds=wp.array(np.append(flaw_set.thresholds, np.inf).astype(fdt), dtype=T.Real, device=device),
        order=wp.array(np.arange(len(data["m"]), dtype=np.int32), dtype=wp.int32, device=device),
        material_names=names, body_names=[b.name for b in scenario.bodies], dimension=d, precision=prec,
        gravity=tuple(float(c) for c in scenario.simulation.gravity))
    tensor = tensor_damage(materials, bool(flaw_set.thresholds.size > 0))
    state = State(len(data["m"]), prec, device, damage_tensor=tensor)
    state.position.assign(data["x"].astype(fdt))
    state.velocity.assign(data["v"].astype(fdt))
    state.density.assign(data["rho"].astype(fdt))
    state.internal_energy.assign(data["e"].astype(fdt))
    state.smoothing_length.assign(data["h"].astype(fdt))
    state.distension.assign(data["alpha"].astype(fdt))
    extent = tuple(float(e) for e in np.ptp(data["x"], axis=0))
    config = run_config(scenario, materials, bool(flaw_set.thresholds.size > 0), extent)
    return Setup(model=model, state=state, config=config, materials=materials, flaws=flaw_set,
                 h_max=float(data["h"].max()), extent=extent)


def run_config(scenario: Scenario, materials: list[Material], damage: bool,
               extent: tuple[float, float, float]) -> StepperConfig:
    """The step configuration of the particles :func:`particles` gives: strength, porosity, the
    crack front and tensor damage from the materials and ``damage`` (some particle has flaws:
    :func:`seed_flaws`), ``extent`` the particles' box at the start (m, per axis)."""
    return step_config(scenario, strength=any(m.shear_modulus > 0.0 for m in materials), damage=damage, extent=extent,
                       porosity=any(m.porosity != "none" for m in materials),
                       crack_front=crack_front_flags(materials, damage), tensor_damage=tensor_damage(materials, damage),
                       nonlocal_damage=damage and any(m.nonlocal_radius > 0.0 for m in materials))


def eos_tables(scenario: Scenario, materials: list[Material], precision: str, device):
    """The tabulated-EOS materials' tables on ``device`` (kernels/physics/eos/tabulated.py); a
    table whose nodes merge in ``precision`` is the scenario's error, naming the material's key.
    A porous material's matrix EOS is evaluated without the tables (kernels/physics/eos/__init__.py
    ``solid_pressure_and_sound_speed``), so porosity and a tabulated EOS in one run are refused."""
    porous = [m for m in materials if m.porosity != "none"]
    tabled = [m for m in materials if m.eos == tabulated.MODEL.name]
    if porous and tabled:
        raise input_error(scenario, f"materials.{porous[0].name}.porosity",
                          f"porosity cannot be combined with a tabulated EOS in one run (material {tabled[0].name} "
                          f"has eos = \"{tabulated.MODEL.name}\"): the porous matrix EOS is evaluated without the "
                          "tables; give one of them an analytic EOS")
    try:
        return tabulated.pack_tables(materials, precision, device)
    except tabulated.TableError as err:
        raise input_error(scenario, f"materials.{err.material}.eos_table", str(err)) from None


def crack_front_flags(materials: list[Material], damage: bool) -> tuple[int, ...]:
    """Per material (material-id order) 1 where its cracks grow on into the neighbours
    (probabilistic flaws with ``crack_front`` = 1: kernels/physics/damage.py ``build_front``);
    empty where no material's do, or no particle has flaws."""
    flags = tuple(int(m.flaw_model == "probabilistic" and m.crack_front == 1.0 and m.damage_model == "scalar")
                  for m in materials)
    return flags if damage and any(flags) else ()


def tensor_damage(materials: list[Material], damage: bool) -> bool:
    """Whether the run holds damage tensors: some material has ``damage_model = "tensor"`` and some
    particle has flaws (kernels/physics/damage.py ``build_tensor``)."""
    return damage and any(m.damage_model == "tensor" for m in materials)


def step_config(scenario: Scenario, strength: bool, damage: bool,
                extent: tuple[float, float, float] | None = None, porosity: bool = False,
                crack_front: tuple[int, ...] = (), tensor_damage: bool = False,
                nonlocal_damage: bool = False) -> StepperConfig:
    """The step configuration: every field named as in the ``[sph]`` or ``[simulation]`` table comes
    from there; ``strength`` (some material has a shear modulus), ``damage`` (some particle has
    flaws), ``extent`` (the particles' box, m) and ``porosity`` (some material is porous) are
    given, and ``crack_front`` (``crack_front_flags``), ``tensor_damage`` (``tensor_damage``) and
    ``nonlocal_damage`` (some material with flaws has a ``nonlocal_radius``). The
    artificial stress is off without strength and an unset ``dt_max`` is no limit.
    (The cell size is a launch setting: sphwarp/stepping/launch.py.)"""
    sph, sim = scenario.sph, scenario.simulation
    values = {}
    for f in dataclasses.fields(StepperConfig):
        for table in (sph, sim):
            if f.name in type(table).model_fields:
                values[f.name] = getattr(table, f.name)
    values.update(
        strength=strength, damage=damage, domain_extent=extent, porosity=porosity, crack_front=crack_front,
        tensor_damage=tensor_damage, nonlocal_damage=nonlocal_damage,
        artificial_stress=sph.artificial_stress if strength else 0.0,
        dt_max=sim.dt_max if sim.dt_max is not None else 1.0e30)
    return StepperConfig(**values)


#: Lattice points made at a time by :func:`layout` and :func:`block_particles` (a decomposed run's
#: start: a rank's part of the particles without the rest): bounds their host memory to a few
#: hundred bytes a point of this, or a slab of the lattice (shape_slabs) where one holds more.
CHUNK_POINTS = 1 << 16

_COLUMNS = ("x", "v", "m", "h", "rho", "e", "mat", "body", "dx", "alpha")


def particles(scenario: Scenario) -> tuple[dict[str, np.ndarray], list[Material], list[str]]:
    """The bodies' particles as host columns (``x``, ``v``: (N, 3); ``m``, ``h``, ``rho``, ``e``,
    ``dx``, ``alpha`` (the distension): (N,) floats; ``mat``, ``body``: (N,) int32 ids), the
    materials in material-id order and their names."""
    cols: dict[str, list[np.ndarray]] = {k: [] for k in _COLUMNS}
    for b in range(len(scenario.bodies)):
        x, volume = _fill(scenario, b)
        if len(x) == 0:
            raise _no_particle(scenario, b)
        for k, v in _body_columns(scenario, b, x, volume).items():
            cols[k].append(v)
    return {k: np.concatenate(v) for k, v in cols.items()}, run_materials(scenario), scenario.material_names()


def run_materials(scenario: Scenario) -> list[Material]:
    """The scenario's resolved materials in material-id order."""
    resolved = scenario.materials_resolved()
    return [resolved[n] for n in scenario.material_names()]


def _slabs(scenario: Scenario, b: int) -> geometry.Slabs:
    """Body ``b``'s lattice as slabs (sphwarp/setup/geometry.py ``shape_slabs``); a mesh file that
    is not a mesh is the scenario's error."""
    body = scenario.bodies[b]
    try:
        return geometry.shape_slabs(body.shape, body.dx, scenario.simulation.dimension, body.lattice)
    except geometry.MeshError as err:
        raise input_error(scenario, f"bodies.{b}.shape.file", f"mesh {body.shape.file}: {err}") from None


def _fill(scenario: Scenario, b: int) -> tuple[np.ndarray, np.ndarray]:
    """Body ``b``'s particles: positions (N, 3) m and volumes (N,) m^d."""
    slabs = _slabs(scenario, b)
    return slabs.make(0, slabs.count)


def _no_particle(scenario: Scenario, b: int):
    body = scenario.bodies[b]
    return input_error(scenario, f"bodies.{b}.dx", f"body {body.name!r} holds no particle: its shape is "
                       f"smaller than dx = {body.dx} or, for a mesh, not a closed surface")


def _body_columns(scenario: Scenario, b: int, x: np.ndarray, volume: np.ndarray) -> dict[str, np.ndarray]:
    """The :func:`particles` columns of body ``b``'s particles at ``x`` (m) of ``volume`` (m^d).
    Every value is the particle's own (its position, its body's data), so a part of the body's
    particles gets the whole body's values to the bit."""
    body = scenario.bodies[b]
    mat = scenario.materials_resolved()[body.material]
    n = len(x)
    rho = body.density if body.density is not None else mat.initial_density
    return {"x": x, "v": geometry.initial_velocity(body.velocity, x), "m": rho * volume,
            "h": np.full(n, scenario.sph.h_factor * body.dx), "rho": np.full(n, rho),
            "e": np.full(n, body.internal_energy),
            "mat": np.full(n, scenario.material_names().index(body.material), dtype=np.int32),
            "body": np.full(n, b, dtype=np.int32), "dx": np.full(n, body.dx),
            "alpha": np.full(n, mat.porous_alpha0 if mat.porosity != "none" else 1.0)}


@dataclasses.dataclass
class Layout:
    """The scenario's particles counted without being kept (:func:`layout`).

    Attributes:
        counts: the particles of each body.
        slabs: each body's lattice as slabs (sphwarp/setup/geometry.py ``Slabs``).
        chunks: the particle order in pieces (body, first slab, end slab, first particle, particles),
            each made of at most about :data:`CHUNK_POINTS` lattice points.
        low, high: the particles' box (m, per axis).
        h_max: the largest initial smoothing length (m).
    """

    counts: list[int]
    slabs: list[geometry.Slabs]
    chunks: list[tuple[int, int, int, int, int]]
    low: np.ndarray
    high: np.ndarray
    h_max: float

    @property
    def n(self) -> int:
        return int(sum(self.counts))

    @property
    def extent(self) -> tuple[float, float, float]:
        """The particles' box at the start (m, per axis): :func:`build`'s ``extent``."""
        return tuple(float(e) for e in self.high - self.low)


def layout(scenario: Scenario, chunk: int = CHUNK_POINTS) -> Layout:
    """The scenario's particles counted chunk by chunk (``chunk`` lattice points at a time, the
    chunks let go): per body the count, the box, the largest h; the errors of :func:`particles`
    (a body without particle) and :func:`boundaries` (a boundary that selects none), raised as
    there. What a decomposed run's rank knows of the whole run before it makes its own part
    (:func:`block_particles`)."""
    d = scenario.simulation.dimension
    names = [b.name for b in scenario.bodies]
    moving = [(k, bc) for k, bc in enumerate(scenario.boundaries) if isinstance(bc, VelocityBoundary)]
    selected = {k: 0 for k, _ in moving}
    counts, all_slabs, chunks = [], [], []
    low, high = np.full(3, np.inf), np.full(3, -np.inf)
    first = 0
    for b, body in enumerate(scenario.bodies):
        slabs = _slabs(scenario, b)
        cuts = _cuts(slabs.generated, chunk)
        n = 0
        for a, e in zip(cuts[:-1], cuts[1:]):
            x, _ = slabs.make(a, e)
            chunks.append((b, int(a), int(e), first + n, len(x)))
            n += len(x)
            if len(x):
                low, high = np.minimum(low, x.min(axis=0)), np.maximum(high, x.max(axis=0))
                ids = np.full(len(x), b, dtype=np.int32)
                for k, bc in moving:
                    selected[k] += int(np.count_nonzero(_selection(bc, names, d, ids, x)))
        if n == 0:
            raise _no_particle(scenario, b)
        counts.append(n)
        all_slabs.append(slabs)
        first += n
    for k, bc in moving:
        if not selected[k]:
            raise input_error(scenario, f"boundaries.{k}", f"selects no particle of body {bc.body!r}")
    h_max = max(scenario.sph.h_factor * body.dx for body in scenario.bodies)
    return Layout(counts=counts, slabs=all_slabs, chunks=chunks, low=low, high=high, h_max=float(h_max))


def _cuts(generated: np.ndarray, chunk: int) -> np.ndarray:
    """Slab indices that cut consecutive slabs into runs of about ``chunk`` lattice points (a slab
    of more stays whole), from 0 to the slab count."""
    if generated.size == 0:
        return np.zeros(1, dtype=np.int64)
    group = (np.cumsum(generated) - 1) // max(int(chunk), 1)
    return np.concatenate([[0], np.flatnonzero(np.diff(group)) + 1, [generated.size]])


def block_particles(scenario: Scenario, keep: tuple[int, int], lay: Layout) -> dict[str, np.ndarray]:
    """The :func:`particles` columns of the particles ``keep`` = (lo, hi) of the particle order
    only, made from the chunks of ``lay`` (:func:`layout`) that hold them and written into
    columns of hi - lo: the same values to the bit (every point of a lattice, and every column of
    a particle, is computed from its own data)."""
    lo, hi = keep
    empty = _body_columns(scenario, 0, np.zeros((0, 3)), np.zeros(0))
    cols = {k: np.empty((hi - lo, *v.shape[1:]), dtype=v.dtype) for k, v in empty.items()}
    for b, a, e, first, n in lay.chunks:
        if n == 0 or first + n <= lo or first >= hi:
            continue
        x, volume = lay.slabs[b].make(a, e)
        start, end = max(lo - first, 0), min(hi - first, n)
        for k, v in _body_columns(scenario, b, x[start:end], volume[start:end]).items():
            cols[k][first + start - lo:first + end - lo] = v
    return cols


def art_offsets(scenario: Scenario, device) -> np.ndarray:
    """The consistent artificial stress's lattice weight c of each body (0 in Monaghan's form,
    ``sph.artificial_stress_consistent = false``; kernels/physics/momentum_energy.py), float64."""
    sph, sim = scenario.sph, scenario.simulation
    if not sph.artificial_stress_consistent:
        return np.zeros(len(scenario.bodies))
    return np.array([artificial_stress_offset(sim.dimension, sph.kernel, sph.h_factor, sph.artificial_stress_exponent,
                                              body.lattice, sim.precision, device) for body in scenario.bodies])


def artificial_stress_offset(dimension: int, kernel: str, h_factor: float, exponent: float, lattice: str,
                             precision: str = "float64", device=None) -> float:
    """The consistent artificial stress's weight c = sum_j f_ij^n r_ij W'_ij / sum_j r_ij W'_ij over
    the neighbours of a particle inside an ideal lattice (kernels/physics/momentum_energy.py), with h =
    h_factor dx; it does not depend on dx. Evaluated with the run's own kernel functions. The "rings"
    lattice takes the cubic one's (away from the axis its points sit about dx apart in both
    directions of the plane and along the axis, as on the cubic lattice)."""
    reach = 2.0 * h_factor + 2.0
    lattice = "cubic" if lattice == "rings" else lattice
    pts = geometry.lattice_points([-reach] * 3, [reach] * 3, 1.0, dimension, lattice)
    centre = pts[np.argmin(np.linalg.norm(pts - pts.mean(axis=0), axis=1))]
    offsets = centre - pts
    r = np.linalg.norm(offsets, axis=1)
    offsets = offsets[(r > 0.0) & (r < 2.0 * h_factor)]
    T = real_types(precision)
    p = T.SPHParams()
    p.dimension = dimension
    p.kernel_type = KERNEL_TYPES[kernel]
    out = wp.zeros(len(offsets), dtype=wp.types.vector(2, T.Real), device=device)
    wp.launch(artificial_stress_kernels.build(precision).lattice_weights, dim=len(offsets),
              inputs=[wp.array(offsets.astype(T.np_dtype), dtype=T.vec3, device=device), T.Real(h_factor),
                      T.Real(1.0), T.Real(exponent), p], outputs=[out], device=device)
    fn, rdw = out.numpy().astype(np.float64).T
    return float(np.sum(fn * rdw) / np.sum(rdw))


def seed_flaws(scenario: Scenario, counts, keep: tuple[int, int] | None = None,
               chunk: int = flaw_seeding.CHUNK) -> flaw_seeding.Flaws:
    """Weibull flaws (sphwarp/setup/flaws.py) for the bodies of brittle materials (weibull_k > 0),
    reproducible from simulation.seed; ``counts``: the particles of each body. With ``keep`` =
    (lo, hi): every body's draws made, in bounded chunks, the flaws of the particles lo .. hi - 1
    kept (a decomposed run's rank: sphwarp/parallel/start.py; ``chunk`` draws at a time); the bodies
    after hi drawn for no one."""
    d = scenario.simulation.dimension
    rng = np.random.default_rng(scenario.simulation.seed)
    parts = []
    materials = scenario.materials_resolved()
    first = 0  # the body's first particle
    for b, body in enumerate(scenario.bodies):
        n = int(counts[b])
        mine = None if keep is None else (min(max(keep[0] - first, 0), n), min(max(keep[1] - first, 0), n))
        past = keep is not None and first >= keep[1]  # (no later draw is anyone's)
        first += n
        mat = materials[body.material]
        if mat.weibull_k > 0.0 and not past:
            vol = flaw_seeding.flaw_volume(n, body.dx, d, geometry.particle_volume(body.dx, d, body.lattice))
            if mat.flaw_model == "probabilistic":
                parts.append(flaw_seeding.seed_probabilistic(n, vol, mat.weibull_k, mat.weibull_m, rng, keep=mine,
                                                                     chunk=chunk))
            else:
                parts.append(flaw_seeding.seed_body(n, vol, mat.weibull_k, mat.weibull_m, rng, factor=mat.flaw_factor,
                                                    keep=mine, chunk=chunk))
        else:
            kept = n if mine is None else mine[1] - mine[0]
            parts.append(flaw_seeding.Flaws(np.zeros(kept + 1, dtype=np.int64), np.zeros(0)))
    result = flaw_seeding.concatenate(parts)
    if result.thresholds.size >= 2**31 - 1:
        raise SimulationError(f"{result.thresholds.size} flaws exceed the int32 index range of the flaw table")
    return result


def boundaries(scenario: Scenario, data: dict[str, np.ndarray], check: bool = True
               ) -> tuple[np.ndarray, np.ndarray, list]:
    """Per-particle velocity constraints (mask and prescribed velocity, (N, 3) each) and the mirror
    planes (``boundary.Plane`` structs) of the scenario's boundaries, for the particles ``data``
    (:func:`particles` or :func:`block_particles` columns); ``check``: a velocity boundary that
    selects none of them is the scenario's error (a part of the particles: :func:`layout` checks)."""
    n = len(data["m"])
    mask = np.zeros((n, 3))
    prescribed = np.zeros((n, 3))
    planes = []
    Plane = boundary_kernels.build(scenario.simulation.precision).Plane
    names = [b.name for b in scenario.bodies]
    d = scenario.simulation.dimension
    for k, b in enumerate(scenario.boundaries):
        if isinstance(b, VelocityBoundary):
            sel = _selection(b, names, d, data["body"], data["x"])
            if check and not sel.any():
                raise input_error(scenario, f"boundaries.{k}", f"selects no particle of body {b.body!r}")
            for c in b.components:
                a = "xyz".index(c)
                mask[sel, a] = 1.0
                prescribed[sel, a] = data["v"][sel, a] if b.keep_initial else b.velocity[a]
        else:
            p = Plane()
            p.normal = b.normal
            p.offset = float(np.dot(b.normal, b.point))
            p.friction = b.friction
            planes.append(p)
    return mask, prescribed, planes


def _selection(boundary: VelocityBoundary, names: list[str], dimension: int, body: np.ndarray,
               x: np.ndarray) -> np.ndarray:
    """The particles (``body`` ids, positions ``x`` (m)) a velocity boundary holds: its body's, in
    its region where it has one."""
    sel = body == names.index(boundary.body)
    if boundary.region is not None:
        lo, hi = np.asarray(boundary.region.min), np.asarray(boundary.region.max)
        sel &= np.all((x[:, :dimension] >= lo[:dimension]) & (x[:, :dimension] <= hi[:dimension]), axis=1)
    return sel
