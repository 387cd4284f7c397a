"""Grady-Kipp tensile fragmentation with Weibull flaws (Benz & Asphaug 1994, Icarus 107, 98,
sec. 3; 1995, Comput. Phys. Commun. 87, 253; Grady & Kipp 1980).

Each particle carries its flaws' activation strains (sphwarp/setup/flaws.py, ascending). Per step:
- local tensile strain eps = sigma_t / E, sigma_t the largest principal value of the
  undamaged stress -p I + S (no activation when sigma_t <= 0); this equals Benz & Asphaug's
  sigma_damaged / ((1 - D) E), since the stress the material carries is (1 - D) times it;
- n_now = number of flaws with threshold <= eps; n_act = max over time of n_now (flaws, once
  active, stay active);
- growth while in tension: d(D^(1/3))/dt = n_now^(1/3) c_g / R_s, c_g = 0.4 c_l the crack
  speed and R_s = h the particle's flaw size. Each active flaw grows a crack whose volume is
  (c_g t)^3 (Grady & Kipp 1980), so n flaws give D = n (c_g t / R_s)^3, hence the cube root;
  in the continuum limit (many flaws per particle) this form yields the Grady-Kipp law
  sigma_peak ~ edot^(3/(m+3)) under a constant strain rate, where a rate linear in n (the
  issue text; miluphcuda's internal_forces.cu: d(D^(1/DIM))/dt = n_active c_g / h) gives
  edot^(1/(m+1)) and Spheral's n/n_tot (TensorDamagePolicy.cc) about the same. With the
  ~ln N flaws per particle of the seeding and the cap below, the law holds only in the window
  n_tot/(m+4) < mu_peak < n_tot (mu the mean active flaws per particle at the peak), a factor
  (m+4)^((m+3)/(3m)) = 3.1 in strain rate for m = 9, at a time to peak of 1-2 R_s/c_g: slower,
  the cap makes the peak rate-independent; faster, every flaw is active and the growth time
  fixes it (slope -> 1). Derivation and NumPy model: tests/rod_model.py;
- D <= n_act / n_tot (a particle with few active flaws cannot be fully damaged), D never
  decreases, D <= 1.
D^(1/3) is integrated with a forward step from the rate of the last evaluation: with a
constant rate this is exact, D(t) = n (c_g t / h)^3. The time step is limited so that D^(1/3)
grows by at most DAMAGE_STEP per step.

``flaw_model = "probabilistic"`` (after the resolution-aware flaws of Owen et al.'s
ProbabilisticDamageModel in Spheral; derivation and NumPy model in tests/rod_model.py and
docs/physics.md) stores two numbers per particle instead of the flaw list: its weakest flaw's
activation strain eps_min and the expected number of flaws at or below it, x = k V eps_min^m
(V the particle's flaw volume; x is an exponential variate drawn on the host, so that the
weakest flaw of any set of particles has the Weibull law of their whole volume). Flaws above
eps_min follow in closed form: at a local strain eps >= eps_min the particle has on average
n(eps) = 1 + x ((eps / eps_min)^m - 1) active flaws (Poisson, given the weakest at eps_min), with
no cap from a finite list, and
- growth d(D^(1/3))/dt = (1 + gamma_m^3 (n - 1))^(1/3) c_g / h: one flaw grows one crack,
  D = (c_g t / h)^3, and many flaws activated under a constant strain rate (n ~ t^m) give
  Grady & Kipp's sum of crack volumes sum_j (c_g (t - t_j) / h)^3 = 6 m! / (m+3)! n (c_g t / h)^3
  exactly with gamma_m^3 = 6 m! / (m+3)! ((m+3)/3)^3 (0.291 for m = 9: the plain n^(1/3) would
  overstate that sum by 1/gamma_m^3);
- D <= 1 once the weakest flaw is active (the count is not bounded, so no n/n_tot cap);
  ``active_flaws`` holds the largest n(eps) reached (0 before eps_min);
- the crack front (material key ``crack_front``, default 1; ``crack_front`` below, a kernel of its
  own after the per-particle pass): Grady & Kipp's crack grows at c_g for as long as the material
  around it is in tension, not only inside the particle whose flaw started it. A particle in
  tension next to a fully damaged brittle particle that lies in its crack plane (the neighbour j
  within 1.25 lattice spacings with r_ij . sigma_i r_ij <= sigma_1 |r_ij|^2 / 2: the normal stress
  along r_ij at most half the largest principal stress sigma_1) has the crack entering it: it
  grows at least as a single flaw does, d(D^(1/3))/dt >= c_g / h, so the front advances about a
  spacing per h / c_g. Without it a crack stops at its particle's edge until the rising load
  activates a neighbour's own flaws, whose typical strength exceeds the body's weakest by
  N^(1/m) (N brittle particles): the body's strength then falls short of the weakest link's
  V^(-1/m), the more so the more particles resolve it (docs/verification.md, probabilistic flaws).
  With ``fracture_toughness`` = K_IC > 0 the crack enters only a particle whose stress intensity,
  estimated from its own largest principal stress as K = sigma_1 sqrt(2 pi dx) / TIP_RATIO (dx its
  lattice spacing), reaches K_IC (Griffith and Irwin's criterion; TIP_RATIO below).
  In a run decomposed over MPI ranks (sphwarp/parallel/) a rank evaluates its own rows only and
  takes a ghost for flawed where its owner is (``n_rows``, the stepper's ``front_flaw_offsets``);
- nonlocal damage (material key ``nonlocal_radius`` R > 0; ``build_nonlocal``, a kernel of its own
  between the per-particle pass and the front): the per-particle pass writes the local tensile
  strain instead of the rate, and the rate comes from the averages of the strain and of the
  neighbours' counts over the intact brittle material within R (one device only).
"""

import functools
import math
from types import SimpleNamespace

import warp as wp

from sphwarp.kernels.neighbors import cells, neighbor_list, traversal
from sphwarp.kernels.physics import momentum_energy, strength
from sphwarp.kernels.device.types import module_name, real_types
from sphwarp.kernels.physics.models import Derived, ModelSpec, Parameter, registry, require


#: The flaw models (material key ``flaw_model``) and the device tag ``flaw_model_id`` of each.
FLAW_MODELS = {"explicit": 0, "probabilistic": 1}
#: The damage models (material key ``damage_model``) and the device tag ``damage_model_id`` of each:
#: one scalar D per particle (Benz & Asphaug), or a symmetric damage tensor (``build_tensor``).
DAMAGE_MODELS = {"scalar": 0, "tensor": 1}

#: Probabilistic model: the closed-form count above the weakest flaw is held at this many flaws
#: per particle (the growth rate, and so the damage time-step limit, stays bounded; a particle
#: with this many active flaws fails in 1/(100 gamma_m) of a crack growth time h / c_g anyway).
COUNT_MAX = 1.0e6


def growth_factor(m: float) -> float:
    """gamma_m^3 = 6 m! / (m+3)! ((m+3)/3)^3 (-): the ratio of Grady & Kipp's (1980) sum of crack
    volumes, sum_j (c_g (t - t_j))^3 over flaws activated as t^m, to the cube of the n^(1/3)
    growth law's integral (int n^(1/3) c_g dt)^3 for the same flaws."""
    return 6.0 * math.exp(math.lgamma(m + 1.0) - math.lgamma(m + 4.0)) * ((m + 3.0) / 3.0) ** 3


def _check(p: dict) -> None:
    if p.get("weibull_k", 0.0) > 0:
        require(p.get("weibull_m", 0.0) > 0, "weibull_m", "weibull_m must be positive when weibull_k is set")
    model = p.get("flaw_model", "explicit")
    require(model in FLAW_MODELS, "flaw_model",
            f"unknown flaw_model {model!r}; known: {', '.join(FLAW_MODELS)}")
    require(not (model == "probabilistic" and p.get("flaw_factor", 1.0) != 1.0), "flaw_factor",
            "flaw_factor applies to flaw_model = \"explicit\" only (the probabilistic model lists no flaws)")
    front = p.get("crack_front", 1.0)
    require(front in (0.0, 1.0), "crack_front", f"crack_front must be 0 or 1, got {front}")
    require(model == "probabilistic" or front == 1.0, "crack_front",
            "crack_front applies to flaw_model = \"probabilistic\" only (explicit flaws grow inside their particle)")
    require(p.get("fracture_toughness", 0.0) == 0.0
            or (model == "probabilistic" and front == 1.0 and p.get("damage_model", "scalar") == "scalar"),
            "fracture_toughness", "fracture_toughness gates the crack front: it needs flaw_model = \"probabilistic\", "
            "crack_front = 1 and damage_model = \"scalar\" (tensor damage has no front)")
    require(p.get("nonlocal_radius", 0.0) == 0.0
            or (model == "probabilistic" and p.get("damage_model", "scalar") == "scalar"), "nonlocal_radius",
            "nonlocal_radius averages the probabilistic flaws' counts: it needs flaw_model = \"probabilistic\" and "
            "damage_model = \"scalar\"")
    kind = p.get("damage_model", "scalar")
    require(kind in DAMAGE_MODELS, "damage_model",
            f"unknown damage_model {kind!r}; known: {', '.join(DAMAGE_MODELS)}")
    if kind == "tensor":
        require(p.get("weibull_k", 0.0) > 0, "damage_model",
                "damage_model = \"tensor\" needs flaws (weibull_k > 0)")
        require(p.get("shear_modulus", 0.0) > 0, "damage_model",
                "damage_model = \"tensor\" needs a shear modulus (Hooke's strain activates its flaws)")
        carried = [m.name for m in registry().strength if m.damage_in_strength]
        require(p.get("strength") not in carried, "damage_model",
                f"damage_model = \"tensor\" needs a strength model that does not carry the damage itself "
                f"(not {', '.join(carried)})")


#: The damage model's declaration (kernels/physics/models.py): the Weibull flaw distribution
#: (seeded on the host, sphwarp/setup/flaws.py) and the crack speed the device reads.
MODEL = ModelSpec(
    kind="damage", name="grady_kipp", description="Grady-Kipp fragmentation on Weibull flaws", check=_check,
    parameters=(
        Parameter("weibull_k", "1/m^d", "Weibull flaw density coefficient k (0: no fracture)", ge=0, device=False),
        Parameter("weibull_m", "-", "Weibull exponent m"),
        Parameter("flaw_factor", "-", "flaw count F >= 1: a brittle body gets F times the N ln N Weibull flaws that "
                  "give each of its N particles one (default 1: Benz & Asphaug's minimum; sampling of the Weibull "
                  "law, converging to Grady-Kipp as F grows); memory 4 bytes per flaw (8 in float64)",
                  default=1.0, ge=1, device=False),
        Parameter("flaw_model", "-", "flaws: \"explicit\" (Benz & Asphaug's list of F N ln N thresholds) or "
                  "\"probabilistic\" (each particle's weakest flaw drawn, the count above it in closed form: "
                  "Grady-Kipp rate scaling wherever the crack growth sets the peak, the weakest flaw's Weibull "
                  "size effect, 2 numbers per particle)",
                  default="explicit", device=False),
        Parameter("crack_front", "-", "probabilistic flaws: 1 (default) lets a crack grow on from a fully damaged "
                  "particle into its tensile neighbours in the crack plane at the crack speed (the weakest flaw "
                  "breaks the body: Weibull's size effect); 0 keeps each crack inside its particle",
                  default=1.0, ge=0, device=False),
        Parameter("fracture_toughness", "Pa m^(1/2)", "probabilistic flaws with the crack front: the mode-I "
                  "toughness K_IC a crack needs to enter a tensile neighbour, whose stress intensity is estimated "
                  "from the neighbour's largest principal stress as sigma_1 sqrt(2 pi dx) / TIP_RATIO (0, the "
                  "default: any tension lets it in)", default=0.0, ge=0),
        Parameter("nonlocal_radius", "m", "probabilistic flaws: the radius R of the nonlocal average that drives "
                  "the damage (0, the default: local). A particle in tension is damaged by the strain and the flaws "
                  "of the intact brittle material of its kind within R, weighted by (1 - r^2/R^2)^2 (build_nonlocal): "
                  "the flaws' statistics and the damage band's width are R's, not the spacing's; one device only",
                  ge=0),
        Parameter("damage_model", "-", "\"scalar\" (default: one damage D per particle, Benz & Asphaug) or "
                  "\"tensor\" (a symmetric damage tensor: cracks normal to the principal tensile directions, "
                  "each grown by the flaws its own strain activates; an open crack carries no tension or shear "
                  "across it, a closed one compression; Owen 2010): 9 Reals per particle more in each of the two "
                  "step buffers", default="scalar", device=False, kind="text"),
    ),
    derived=(Derived("crack_speed", "m/s", "crack growth speed c_g = 0.4 c_l",
                     lambda material: 0.4 * material.longitudinal_sound_speed),
             Derived("flaw_model_id", "-", "flaw model tag (FLAW_MODELS)",
                     lambda material: float(FLAW_MODELS[material.flaw_model])),
             Derived("flaw_growth", "-", "probabilistic flaws: gamma_m^3 of the growth law",
                     lambda material: growth_factor(material.weibull_m) if material.weibull_m > 0 else 0.0),
             Derived("damage_model_id", "-", "damage model tag (DAMAGE_MODELS)",
                     lambda material: float(DAMAGE_MODELS[material.damage_model]))),
)

#: Largest change of D^(1/3) in one step.
DAMAGE_STEP = 0.25


@functools.cache
def build(precision: str) -> SimpleNamespace:
    T = real_types(precision)
    Real, mat33, MaterialParams = T.Real, T.mat33, T.MaterialParams
    M = module_name("damage", precision)
    St = strength.build(precision)
    third = 1.0 / 3.0  # folded in Python (see sph_kernel.build)

    @wp.func(module=M)
    def count_below(thresholds: wp.array(dtype=Real), start: int, end: int, eps: Real) -> int:
        """Number of thresholds[start:end] (ascending) <= eps, by bisection."""
        lo = start
        hi = end
        while lo < hi:
            mid = (lo + hi) // 2
            if thresholds[mid] <= eps:
                lo = mid + 1
            else:
                hi = mid
        return lo - start

    @wp.func(module=M)
    def probabilistic_count(eps: Real, eps_min: Real, x: Real, m_exp: Real) -> Real:
        """Mean number of flaws with threshold <= eps of a particle whose weakest is at eps_min,
        with x = k V eps_min^m of them expected there: 1 + x ((eps/eps_min)^m - 1), at most
        COUNT_MAX (0 below eps_min)."""
        if eps < eps_min:
            return Real(0.0)
        return Real(1.0) + wp.min(x * (wp.pow(eps / eps_min, m_exp) - Real(1.0)), Real(COUNT_MAX))

    @wp.func(module=M)
    def growth_rate_at(eps: Real, D: Real, h: Real, start: int, end: int, thresholds: wp.array(dtype=Real),
                       m: MaterialParams, n_act: Real) -> tuple[Real, Real]:
        """(d(D^(1/3))/dt in 1/s, the active-flaw count) of a particle whose local tensile strain
        eps > 0 activates its flaws thresholds[start:end] (end > start; n_act active so far), with
        damage D and smoothing length h (m)."""
        if m.flaw_model_id > Real(0.5):  # probabilistic: thresholds[start:end] = (eps_min, x)
            n_p = probabilistic_count(eps, thresholds[start], thresholds[start + 1], m.weibull_m)
            if n_p <= Real(0.0):
                return Real(0.0), n_act
            n_act = wp.max(n_act, n_p)
            if D >= Real(1.0):
                return Real(0.0), n_act
            g_p = wp.pow(Real(1.0) + m.flaw_growth * (n_p - Real(1.0)), Real(third)) * m.crack_speed / h
            return g_p, n_act
        n_now = count_below(thresholds, start, end, eps)
        if n_now == 0:
            return Real(0.0), n_act
        n_act = wp.max(n_act, Real(n_now))
        if D >= n_act / Real(end - start):
            return Real(0.0), n_act  # at its cap: no growth, no time-step limit
        return wp.pow(Real(n_now), Real(third)) * m.crack_speed / h, n_act

    @wp.func(module=M)
    def growth_rate(sigma: mat33, D: Real, h: Real, start: int, end: int, thresholds: wp.array(dtype=Real),
                    m: MaterialParams, n_act: Real) -> tuple[Real, Real]:
        """(d(D^(1/3))/dt in 1/s, the active-flaw count) of a particle with undamaged stress
        ``sigma``, damage D, smoothing length h, flaws thresholds[start:end] and n_act active."""
        if end <= start:
            return Real(0.0), n_act
        if St.tension_bound(sigma) <= Real(0.0):  # no tension (most particles of an impact)
            return Real(0.0), n_act
        st = St.max_principal(sigma)
        if st <= Real(0.0):
            return Real(0.0), n_act
        return growth_rate_at(st / m.youngs_modulus, D, h, start, end, thresholds, m, n_act)

    @wp.func(module=M)
    def tensile_strain(sigma: mat33, m: MaterialParams) -> Real:
        """The local tensile strain sigma_1 / E of the undamaged stress ``sigma`` (0 without tension)."""
        if St.tension_bound(sigma) <= Real(0.0):
            return Real(0.0)
        return wp.max(St.max_principal(sigma), Real(0.0)) / m.youngs_modulus

    @wp.kernel(module=M)
    def damage_rate(pressure: wp.array(dtype=Real), deviatoric_stress: wp.array(dtype=mat33),
                    damage: wp.array(dtype=Real), h: wp.array(dtype=Real),
                    flaw_offsets: wp.array(dtype=wp.int32), thresholds: wp.array(dtype=Real),
                    material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                    # in-out
                    active_flaws: wp.array(dtype=Real),
                    # outputs
                    rate: wp.array(dtype=Real), dt_signal: wp.array(dtype=Real)):
        """d(D^(1/3))/dt (1/s), the active-flaw count, and the damage time-step limit."""
        i = wp.tid()
        start = flaw_offsets[i]
        end = flaw_offsets[i + 1]
        rate[i] = Real(0.0)
        if end <= start:
            return
        sigma = deviatoric_stress[i] - pressure[i] * wp.identity(n=3, dtype=Real)
        n_old = active_flaws[i]
        g, n_act = growth_rate(sigma, damage[i], h[i], start, end, thresholds, materials[material_id[i]], n_old)
        if n_act != n_old:
            active_flaws[i] = n_act
        if g > Real(0.0):
            rate[i] = g
            wp.atomic_min(dt_signal, 0, Real(DAMAGE_STEP) / g)

    @wp.func(module=M)
    def grown_damage(D: Real, dt: Real, g: Real, n_act: Real, n_tot: int, m: MaterialParams) -> Real:
        """D after a step dt at the rate g of D^(1/3), capped at n_act/n_tot (explicit flaws; 1 for
        probabilistic ones) and 1, never decreasing."""
        if n_tot == 0 or g <= Real(0.0):
            return D
        s = wp.pow(D, Real(third)) + dt * g
        cap = Real(1.0)
        if m.flaw_model_id < Real(0.5):
            cap = wp.min(n_act / Real(n_tot), Real(1.0))
        return wp.max(D, wp.min(s * s * s, cap))

    @wp.kernel(module=M)
    def update_damage(dt: wp.array(dtype=wp.float64), rate: wp.array(dtype=Real),
                      active_flaws: wp.array(dtype=Real), flaw_offsets: wp.array(dtype=wp.int32),
                      material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                      # in-out
                      damage: wp.array(dtype=Real)):
        """D^(1/3) += dt rate, capped at n_act/n_tot (explicit flaws) and 1, never decreasing."""
        i = wp.tid()
        g = rate[i]
        if g > Real(0.0):
            damage[i] = grown_damage(damage[i], Real(dt[0]), g, active_flaws[i], flaw_offsets[i + 1] - flaw_offsets[i],
                                     materials[material_id[i]])

    return SimpleNamespace(damage_rate=damage_rate, update_damage=update_damage, count_below=count_below,
                           growth_rate=growth_rate, growth_rate_at=growth_rate_at, grown_damage=grown_damage,
                           probabilistic_count=probabilistic_count, tensile_strain=tensile_strain)


#: Crack front: a fully damaged neighbour within this many lattice spacings (the nearest ones:
#: 1 spacing on the lattice, with room for a stretch of 25 %; the diagonal ones at 1.41 are not).
FRONT_REACH = 1.25
#: The largest principal stress of the intact particle ahead of an SPH crack's tip, times
#: sqrt(2 pi dx) (dx the lattice spacing), over the stress intensity K of the crack: Irwin's near-tip
#: field K / sqrt(2 pi r) read at r = dx / TIP_RATIO^2. Measured on a pre-cut central crack in a
#: strip (benchmarks/studies/griffith_tip.py; docs/verification.md).
TIP_RATIO = 2.0


@functools.cache
def build_front(precision: str) -> SimpleNamespace:
    """The crack-front kernel (module docstring), in a module of its own: runs without it compile
    nothing of it."""
    T = real_types(precision)
    Real, vec3, mat33, MaterialParams = T.Real, T.vec3, T.mat33, T.MaterialParams
    M = module_name("crack_front", precision)
    tip_scale = 2.0 * math.pi / TIP_RATIO**2  # K = sigma_1 sqrt(tip_scale dx), folded in Python
    St = strength.build(precision)
    CL = cells.build(precision)
    NL = neighbor_list.build(precision)
    Neighbours = traversal.neighbours(precision)

    @wp.func(module=M)
    def in_crack_plane(j: int, xi: vec3, sigma: mat33, s1: Real, reach2: Real, x: wp.array(dtype=vec3),
                       damage: wp.array(dtype=Real), flaw_offsets: wp.array(dtype=wp.int32)) -> int:
        """1 if particle j is a fully damaged brittle particle closer than sqrt(reach2) (m) to xi with
        r . sigma r <= s1 |r|^2 / 2 (r = x_j - xi: the normal stress along r at most half the largest
        principal stress s1, Pa), else 0."""
        if damage[j] < Real(1.0) or flaw_offsets[j + 1] <= flaw_offsets[j]:
            return 0
        r = x[j] - xi
        d2 = wp.dot(r, r)
        if d2 < reach2 and wp.dot(r, sigma @ r) <= Real(0.5) * s1 * d2:
            return 1
        return 0

    @wp.kernel(module=M)
    def crack_front(nb: Neighbours, lanes: int, x: wp.array(dtype=vec3), h: wp.array(dtype=Real),
                    spacing: wp.array(dtype=Real), pressure: wp.array(dtype=Real),
                    deviatoric_stress: wp.array(dtype=mat33), damage: wp.array(dtype=Real),
                    flaw_offsets: wp.array(dtype=wp.int32), material_id: wp.array(dtype=wp.int32),
                    materials: wp.array(dtype=MaterialParams), front_on: wp.array(dtype=wp.int32), radius: Real,
                    n_rows: int,
                    # in-out
                    active_flaws: wp.array(dtype=Real), damage_rate: wp.array(dtype=Real),
                    dt_signal: wp.array(dtype=Real)):
        """Where a fully damaged brittle neighbour lies in the crack plane of a brittle particle in
        tension (probabilistic flaws of a material with ``front_on``): its damage rate at least
        c_g / h (one growing crack), its active count at least 1, and the damage step's limit.

        Thread ``tid`` takes the pair loops' row tid (kernels/neighbors/traversal.py): where the stored
        neighbour list holds the row (``lanes`` threads a row in the pair loops: entry c at
        ``nbr[c // lanes, lanes tid + c % lanes]``) it walks that row, which holds every pair closer
        than 2 h_ij; the rows the list does not hold (no list, or an overflowing row) query the cells,
        which the step has built exactly then, within ``radius`` (m) >= FRONT_REACH times the largest
        spacing.

        Only the particles i < ``n_rows`` are evaluated (a rank's owned ones; all on one device), and
        ``flaw_offsets`` tells only whether a particle has flaws (offsets[j + 1] > offsets[j]): a
        rank passes one whose ghosts have flaws where their owners do (sphwarp/parallel/engine.py)."""
        tid = wp.tid()
        listed = NL.listed(nb.nbr_count, nb.nbr_capacity, tid)
        i = NL.list_particle(nb.grid, nb.nbr_owner, nb.nbr_capacity, tid)
        if i >= n_rows:
            return
        if flaw_offsets[i + 1] <= flaw_offsets[i]:
            return
        if damage[i] >= Real(1.0):
            return
        mid = material_id[i]
        if front_on[mid] == 0:
            return
        m = materials[mid]
        g_one = m.crack_speed / h[i]
        if damage_rate[i] >= g_one:  # its own flaws grow it as fast already
            return
        sigma = deviatoric_stress[i] - pressure[i] * wp.identity(n=3, dtype=Real)
        if St.tension_bound(sigma) <= Real(0.0):
            return
        s1 = St.max_principal(sigma)
        if s1 <= Real(0.0):
            return
        if s1 * wp.sqrt(Real(tip_scale) * spacing[i]) < m.fracture_toughness:  # K below K_IC (0: no gate)
            return
        xi = x[i]
        reach = Real(FRONT_REACH) * spacing[i]
        reach2 = reach * reach
        found = int(0)
        if listed >= 0:
            c = int(0)
            while c < listed and found == 0:
                j = NL.load_entry(nb.nbr, c // lanes, lanes * tid + c % lanes)
                found = in_crack_plane(j, xi, sigma, s1, reach2, x, damage, flaw_offsets)
                c += 1
        else:
            qc, qlo, qhi = CL.query_box(nb.grid, xi, radius)
            while CL.box_more(qc, qlo, qhi) and found == 0:
                qk, qe, qc = CL.next_cell(nb.grid, qc, qlo, qhi, xi, radius)
                while qk < qe:
                    j, qk = CL.take(nb.grid, qk)
                    if j != i and found == 0:
                        found = in_crack_plane(j, xi, sigma, s1, reach2, x, damage, flaw_offsets)
        if found != 0:
            damage_rate[i] = g_one
            if active_flaws[i] < Real(1.0):
                active_flaws[i] = Real(1.0)
            wp.atomic_min(dt_signal, 0, Real(DAMAGE_STEP) / g_one)

    return SimpleNamespace(crack_front=crack_front)


@functools.cache
def build_nonlocal(precision: str) -> SimpleNamespace:
    """The nonlocal damage pass (material key ``nonlocal_radius`` R > 0, probabilistic flaws), in a
    module of its own: runs without it compile nothing of it.

    A local damage law has no length of its own: a crack takes the width of a particle, and how
    much rock a fragmentation breaks changes with the spacing (Bazant & Oh 1983, Mater. Struct.
    16, 155). Integral-type nonlocal damage (Pijaudier-Cabot & Bazant 1987, J. Eng. Mech. 113, 1512;
    Bazant & Jirasek 2002, J. Eng. Mech. 128, 1119) drives each point's damage with an average over
    a material radius R instead. Here, for a particle i in local tension that is not fully damaged,
    over the intact brittle particles j of its material within R (i itself included), with weights
    w_ij = V_j (1 - r_ij^2 / R^2)^2 (Bazant & Jirasek's bell function; V_j = m_j / rho_j):

    - the nonlocal strain eps_i = sum_j w_ij eps_j / sum_j w_ij of the local tensile strains
      eps_j = sigma_1 / E of the undamaged stress (0 in compression; ``tensile_strain``, written by
      the per-particle pass);
    - the flaws' mean count n_i = sum_j w_ij n_j(eps_i) / sum_j w_ij, n_j the probabilistic model's
      count of particle j at that strain (0 below its weakest flaw). Its mean over the particles of
      a volume is the Weibull count k V eps^m of one particle's volume V, whatever the spacing: the
      weakest flaw of the neighbourhood, not of the particle, starts the damage;
    - the growth d(D^(1/3))/dt = n_i^(1/3) c_g / h for n_i < 1 (a flaw of a neighbour: D_i = n_i
      (c_g t / h)^3, the particle's share of the crack volume that flaw grows, so that in 3D the
      neighbourhood is cracked through in about R / c_g) and (1 + gamma_m^3 (n_i - 1))^(1/3) c_g / h
      from n_i = 1 on (the local probabilistic law, kernels/physics/damage.py module docstring).
      The active count is the largest n_i reached.

    Fully damaged particles are left out of both averages: what they have is an opening, not a
    strain, and their flaws are spent. The rate and the damage step's limit are written as the
    per-particle pass writes them for a local material (which leaves this one's rate 0); the crack
    front, where it is on, runs after this pass.

    The neighbours come from the cells, queried within R plus ``margin`` (m: the Verlet skin, by
    which a particle may have moved since the cells were built), the distance tested at the current
    positions; only the particles i < ``n_rows`` are evaluated."""
    T = real_types(precision)
    Real, vec3, MaterialParams = T.Real, T.vec3, T.MaterialParams
    M = module_name("damage_nonlocal", precision)
    CL = cells.build(precision)
    Dm = build(precision)
    third = 1.0 / 3.0  # folded in Python (see sph_kernel.build)

    @wp.func(module=M)
    def member(j: int, mid: int, damage: wp.array(dtype=Real), flaw_offsets: wp.array(dtype=wp.int32),
               material_id: wp.array(dtype=wp.int32)) -> bool:
        """Whether particle j enters material ``mid``'s averages: brittle, of that material, not fully damaged."""
        return flaw_offsets[j + 1] > flaw_offsets[j] and material_id[j] == mid and damage[j] < Real(1.0)

    @wp.func(module=M)
    def bell(r2: Real, R2: Real) -> Real:
        """Bazant & Jirasek's weight (1 - r^2/R^2)^2 inside R, 0 outside."""
        if r2 >= R2:
            return Real(0.0)
        q = Real(1.0) - r2 / R2
        return q * q

    @wp.func(module=M)
    def nonlocal_growth(n: Real, m: MaterialParams, h: Real) -> Real:
        """d(D^(1/3))/dt (1/s) at the mean flaw count n of the neighbourhood."""
        if n <= Real(0.0):
            return Real(0.0)
        if n < Real(1.0):
            return wp.pow(n, Real(third)) * m.crack_speed / h
        return wp.pow(Real(1.0) + m.flaw_growth * (n - Real(1.0)), Real(third)) * m.crack_speed / h

    @wp.func(module=M)
    def averaged(grid: CL.Cells, i: int, query: Real, R2: Real, eps: Real, x: wp.array(dtype=vec3),
                 mass: wp.array(dtype=Real), density: wp.array(dtype=Real), tensile_strain: wp.array(dtype=Real),
                 damage: wp.array(dtype=Real), flaw_offsets: wp.array(dtype=wp.int32),
                 thresholds: wp.array(dtype=Real), material_id: wp.array(dtype=wp.int32), m: MaterialParams):
        """(sum_j w_ij, sum_j w_ij v_j) over the members j within sqrt(R2) of particle i, the cells
        queried within ``query``: v_j the local tensile strain where ``eps`` < 0, else j's
        probabilistic count at the strain ``eps``."""
        xi = x[i]
        mid = material_id[i]
        w_sum = Real(0.0)
        v_sum = Real(0.0)
        qc, qlo, qhi = CL.query_box(grid, xi, query)
        while CL.box_more(qc, qlo, qhi):
            qk, qe, qc = CL.next_cell(grid, qc, qlo, qhi, xi, query)
            while qk < qe:
                j, qk = CL.take(grid, qk)
                if member(j, mid, damage, flaw_offsets, material_id):
                    r = x[j] - xi
                    w = bell(wp.dot(r, r), R2) * mass[j] / density[j]
                    if w > Real(0.0):
                        w_sum += w
                        if eps < Real(0.0):
                            v_sum += w * tensile_strain[j]
                        else:
                            s = flaw_offsets[j]
                            v_sum += w * Dm.probabilistic_count(eps, thresholds[s], thresholds[s + 1], m.weibull_m)
        return w_sum, v_sum

    @wp.kernel(module=M)
    def nonlocal_damage(grid: CL.Cells, x: wp.array(dtype=vec3), h: wp.array(dtype=Real),
                        mass: wp.array(dtype=Real), density: wp.array(dtype=Real),
                        tensile_strain: wp.array(dtype=Real), damage: wp.array(dtype=Real),
                        flaw_offsets: wp.array(dtype=wp.int32), thresholds: wp.array(dtype=Real),
                        material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                        margin: Real, n_rows: int,
                        # in-out
                        active_flaws: wp.array(dtype=Real), damage_rate: wp.array(dtype=Real),
                        dt_signal: wp.array(dtype=Real)):
        """The nonlocal strain, mean flaw count and damage rate of each particle (build_nonlocal)."""
        i = wp.tid()
        if i >= n_rows:
            return
        start = flaw_offsets[i]
        if flaw_offsets[i + 1] <= start or tensile_strain[i] <= Real(0.0) or damage[i] >= Real(1.0):
            return
        mid = material_id[i]
        m = materials[mid]
        R = m.nonlocal_radius
        if R <= Real(0.0):
            return
        query = R + margin
        w_sum, e_sum = averaged(grid, i, query, R * R, Real(-1.0), x, mass, density, tensile_strain, damage,
                                flaw_offsets, thresholds, material_id, m)
        eps = e_sum / w_sum
        w_sum, n_sum = averaged(grid, i, query, R * R, eps, x, mass, density, tensile_strain, damage,
                                flaw_offsets, thresholds, material_id, m)
        n = n_sum / w_sum
        if n > active_flaws[i]:
            active_flaws[i] = n
        g = nonlocal_growth(n, m, h[i])
        if g > Real(0.0):
            damage_rate[i] = g
            wp.atomic_min(dt_signal, 0, Real(DAMAGE_STEP) / g)

    return SimpleNamespace(nonlocal_damage=nonlocal_damage, nonlocal_growth=nonlocal_growth)


#: Tensor damage: a crack family whose damage lies within this of 1 is fully damaged (the scalar
#: ``damage`` 1: fragments, outputs), and a direction within this of its cap grows no more (no
#: time-step limit from it): the rotations and the eigensolver leave them a few ulps short.
FULL_TOLERANCE = 1.0e-5


@functools.cache
def build_tensor(precision: str) -> SimpleNamespace:
    """Tensor damage (``damage_model = "tensor"``; docs/physics.md), in a module of its own: runs
    without it compile nothing of it.

    Each particle carries a symmetric damage tensor D (eigenvalues d_k in [0, 1], eigenvectors m_k:
    the normals of its crack families), after Owen (2010, Proc. 5th SPHERIC workshop, 297) and
    Spheral's TensorDamageModel:

    - growth (``grown``): the flaws are activated by the strain in each direction, the undamaged
      stress sigma = -p I + S through Hooke's law inverted, eps = S / (2 G) - p / (3 K) I (uniaxial
      strain: eps_xx alone, no lateral strain, where sigma / E would put sigma_yy / E there too):
      for each principal direction n of eps, the largest first, with a principal strain e > 0 and
      a tensile normal stress n . sigma n > 0 (no damage in compression, as the scalar model), the
      scalar model's counts and rates at the strain e (``growth_rate_at``) grow the damage along
      n, D0 = |D n| clamped to [0, 1]: D1^(1/3) = D0^(1/3) + dt g, capped and never decreasing as
      the scalar D (``grown_damage``), and D += (D1 - D0) n n^T. D turns with the material (the
      spin W = (L - L^T)/2: D += dt (W D - D W), as S's Jaumann rate), its eigenvalues are kept in
      [0, 1], and the scalar ``damage`` is its largest eigenvalue (fragments, outputs, the
      strength models);
    - carried stress (``carried_stress``): the stress of the strain with each open crack's
      opening taken out. A crack k is open where the normal stress across it is tensile, s =
      m_k . sigma m_k > 0; it opens by d_k s / (K + 4G/3) along m_k, so that (linear elasticity)
      sigma' = sigma - d_k [s / (K + 4G/3) (lambda I + 2 G m_k m_k^T) + t m_k^T + m_k t^T], t =
      sigma m_k - s m_k its shear traction, lambda = K - 2G/3: across the crack the normal stress
      and the shear are (1 - d_k) times the undamaged ones (a fully damaged crack's faces are
      free, sigma' m_k = 0), along it the slabs between the faces carry the plane stress of their
      strain (E / (1 - nu^2) (e_yy + nu e_zz) for m = x), and the crack's opening loads them no more
      (no Poisson tension from it). A closed crack carries its compression and shear in full. The
      open cracks are taken in turn, the most damaged first, each on the stress the ones before
      left (the eigenvectors are orthogonal); three fully damaged open ones leave no stress, as the
      scalar model's D = 1 in all-round tension.
    """
    T = real_types(precision)
    Real, vec3, mat33, MaterialParams = T.Real, T.vec3, T.mat33, T.MaterialParams
    M = module_name("damage_tensor", precision)
    Dm = build(precision)
    St = strength.build(precision)
    Me = momentum_energy.build(precision)
    four_thirds, two_thirds, third = 4.0 / 3.0, 2.0 / 3.0, 1.0 / 3.0  # folded in Python (see sph_kernel.build)
    full = 1.0 - FULL_TOLERANCE

    @wp.func(module=M)
    def column(a: mat33, k: int) -> vec3:
        return vec3(a[0, k], a[1, k], a[2, k])

    @wp.func(module=M)
    def descending(v: vec3) -> wp.vec3i:
        """The indices of v's components from the largest to the smallest (ties: the lower index first)."""
        a = int(0)
        b = int(1)
        c = int(2)
        if v[a] < v[b]:
            a = 1
            b = 0
        if v[b] < v[c]:
            t = b
            b = c
            c = t
        if v[a] < v[b]:
            t = a
            a = b
            b = t
        return wp.vec3i(a, b, c)

    @wp.func(module=M)
    def bounded(D: mat33) -> tuple[mat33, Real]:
        """(D with its eigenvalues clamped to [0, 1], the scalar damage: its largest eigenvalue, 1
        from 1 - FULL_TOLERANCE up)."""
        V, d = wp.eig3(D)
        lo = wp.min(d[0], wp.min(d[1], d[2]))
        hi = wp.max(d[0], wp.max(d[1], d[2]))
        largest = wp.clamp(hi, Real(0.0), Real(1.0))
        if largest >= Real(full):  # (the eigensolver's round-off: fully damaged, as fragments read it)
            largest = Real(1.0)
        if lo >= Real(0.0) and hi <= Real(1.0):
            return D, largest
        out = mat33()
        for k in range(3):
            n = column(V, k)
            out = out + wp.clamp(d[k], Real(0.0), Real(1.0)) * wp.outer(n, n)
        return out, largest

    @wp.func(module=M)
    def carried_stress(m: MaterialParams, pressure: Real, deviatoric_stress: mat33, D: mat33) -> mat33:
        """sigma' (Pa): the stress sigma = S - p I with the opening of D's open cracks taken out
        (module docstring: across an open crack k the normal stress and the shear (1 - d_k) times,
        the slabs between its faces in plane stress; closed cracks carry in full)."""
        sigma = deviatoric_stress - pressure * wp.identity(n=3, dtype=Real)
        if wp.trace(D) <= Real(0.0):  # undamaged (D's eigenvalues are >= 0)
            return sigma
        V, d = wp.eig3(D)
        modulus = m.bulk_modulus + Real(four_thirds) * m.shear_modulus  # K + 4G/3 = lambda + 2G
        lam = m.bulk_modulus - Real(two_thirds) * m.shear_modulus
        I3 = wp.identity(n=3, dtype=Real)
        order = descending(d)  # the most damaged family first
        for r in range(3):
            k = order[r]
            if d[k] > Real(0.0):
                n = column(V, k)
                t = sigma @ n
                s = wp.dot(n, t)
                if s > Real(0.0):  # open
                    shear = t - s * n
                    release = (s / modulus) * (lam * I3 + Real(2.0) * m.shear_modulus * wp.outer(n, n))
                    sigma = sigma - wp.min(d[k], Real(1.0)) * (release + wp.outer(shear, n) + wp.outer(n, shear))
        return sigma

    @wp.func(module=M)
    def elastic_strain(sigma: mat33, m: MaterialParams) -> mat33:
        """The strain (-) of the symmetric stress sigma (Pa) by Hooke's law inverted with the
        material's K and G: dev(sigma) / (2 G) + tr(sigma) / (9 K) I."""
        tr = wp.trace(sigma)
        I3 = wp.identity(n=3, dtype=Real)
        dev = sigma - (tr / Real(3.0)) * I3
        return dev / (Real(2.0) * m.shear_modulus) + (tr / (Real(9.0) * m.bulk_modulus)) * I3

    @wp.func(module=M)
    def grown(D: mat33, L: mat33, sigma: mat33, dt: Real, h: Real, start: int, end: int,
              thresholds: wp.array(dtype=Real), m: MaterialParams, n_act: Real) -> tuple[mat33, Real, Real, Real]:
        """(D after a step dt (s), its largest eigenvalue, the largest d(D^(1/3))/dt (1/s) of the
        step's directions whose D^(1/3) lies more than DAMAGE_STEP below its cap (the time-step
        limit: a smaller gap is closed in one step without overshooting), the active-flaw count)
        of a particle with damage tensor D, velocity
        gradient L (1/s), undamaged stress sigma (Pa), smoothing length h (m) and flaws
        thresholds[start:end] (end > start), n_act of them active so far."""
        W = Real(0.5) * (L - wp.transpose(L))
        D = D + dt * (W @ D - D @ W)
        D = Real(0.5) * (D + wp.transpose(D))
        g_max = Real(0.0)
        sym = Real(0.5) * (sigma + wp.transpose(sigma))
        e_sym = elastic_strain(sym, m)
        if St.tension_bound(e_sym) > Real(0.0):
            V, e = wp.eig3(e_sym)
            order = descending(e)  # the principal directions from the largest principal strain down
            for r in range(3):
                k = order[r]
                n = column(V, k)
                if e[k] > Real(0.0) and wp.dot(n, sym @ n) > Real(0.0):
                    D0 = wp.clamp(wp.length(D @ n), Real(0.0), Real(1.0))
                    # within FULL_TOLERANCE of its cap a direction grows no more (nor limits the step)
                    D_cap = wp.min(D0 + Real(FULL_TOLERANCE), Real(1.0))
                    g, n_act = Dm.growth_rate_at(e[k], D_cap, h, start, end, thresholds, m, n_act)
                    if g > Real(0.0):
                        D1 = Dm.grown_damage(D0, dt, g, n_act, end - start, m)
                        D = D + (D1 - D0) * wp.outer(n, n)
                        cap = Real(1.0)
                        if m.flaw_model_id < Real(0.5):
                            cap = wp.min(n_act / Real(end - start), Real(1.0))
                        if wp.pow(cap, Real(third)) - wp.pow(D0, Real(third)) > Real(DAMAGE_STEP):
                            g_max = wp.max(g_max, g)  # (a smaller gap to the cap cannot overshoot it)
        D, d_max = bounded(D)
        return D, d_max, g_max, n_act

    @wp.kernel(module=M)
    def output_stress(material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                      pressure: wp.array(dtype=Real), deviatoric_stress: wp.array(dtype=mat33),
                      damage_tensor: wp.array(dtype=mat33),
                      # outputs (the tensor-damage rows only)
                      carried_pressure: wp.array(dtype=Real), carried_deviator: wp.array(dtype=mat33)):
        """The pressure p' = -tr(sigma')/3 and deviator S' = sigma' + p' I (Pa) that a tensor-damage
        particle carries (``carried_stress`` of the pressure held at the material's tension cut-off,
        kernels/physics/momentum_energy.py ``tension_limited``, as in the per-particle pass); the
        other rows are left as they are."""
        i = wp.tid()
        m = materials[material_id[i]]
        if m.damage_model_id < Real(0.5):
            return
        sigma = carried_stress(m, Me.tension_limited(m, pressure[i]), deviatoric_stress[i], damage_tensor[i])
        pr = -wp.trace(sigma) / Real(3.0)
        carried_pressure[i] = pr
        carried_deviator[i] = sigma + pr * wp.identity(n=3, dtype=Real)

    @wp.kernel(module=M)
    def carried_stress_kernel(material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                              pressure: wp.array(dtype=Real), deviatoric_stress: wp.array(dtype=mat33),
                              damage_tensor: wp.array(dtype=mat33),
                              # outputs
                              stress: wp.array(dtype=mat33)):
        """``carried_stress`` of every particle (for tests)."""
        i = wp.tid()
        stress[i] = carried_stress(materials[material_id[i]], pressure[i], deviatoric_stress[i], damage_tensor[i])

    @wp.kernel(module=M)
    def grow_kernel(dt: Real, damage_tensor: wp.array(dtype=mat33), velocity_gradient: wp.array(dtype=mat33),
                    stress: wp.array(dtype=mat33), h: wp.array(dtype=Real),
                    flaw_offsets: wp.array(dtype=wp.int32), thresholds: wp.array(dtype=Real),
                    material_id: wp.array(dtype=wp.int32), materials: wp.array(dtype=MaterialParams),
                    # in-out
                    active_flaws: wp.array(dtype=Real),
                    # outputs
                    grown_tensor: wp.array(dtype=mat33), largest: wp.array(dtype=Real), rate: wp.array(dtype=Real)):
        """``grown`` of every particle with flaws (for tests; as update_particles)."""
        i = wp.tid()
        start = flaw_offsets[i]
        end = flaw_offsets[i + 1]
        if end <= start:
            return
        D, d_max, g, n_act = grown(damage_tensor[i], velocity_gradient[i], stress[i], dt, h[i], start, end,
                                   thresholds, materials[material_id[i]], active_flaws[i])
        grown_tensor[i] = D
        largest[i] = d_max
        rate[i] = g
        active_flaws[i] = n_act

    return SimpleNamespace(carried_stress=carried_stress, grown=grown, bounded=bounded, elastic_strain=elastic_strain,
                           output_stress=output_stress, carried_stress_kernel=carried_stress_kernel,
                           grow_kernel=grow_kernel)
