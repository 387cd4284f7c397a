"""Every physics kernel against a NumPy all-pairs implementation, on a handful of particles.

The NumPy side is written from the equations in the kernels' docstrings (kernels/physics/density.py,
kernels/physics/velocity_gradient.py, kernels/physics/eos/, kernels/physics/momentum_energy.py,
kernels/physics/sph_kernel.py), vectorised over all pairs,
not transcribed from the Warp code. The Warp side runs the real kernels with a ``NeighborGrid``
(sphwarp/stepping/neighbors.py) built on the positions with cell size 2 h_max; the pair loops run three
ways (the ``neighbors`` fixture): scanning the grid, walking a stored neighbour list, and with a
list too short for some particles (those fall back to the grid scan).

Tolerances (relative to the largest magnitude of the compared quantity):
- float64: 1e-10. Both sides evaluate the same formulas on the same inputs in a different
  order; the differences are a few ulps (eps_64 = 1.1e-16) of the largest summand times the
  cancellation ratio (sum |terms| / |sum| < 1e3 here), so 1e-10 leaves a wide margin while any
  wrong constant, sign, index or neighbour set shows up at 1e-3 or more.
- float32: 1e-4. The inputs are rounded to float32 first and the NumPy reference is computed in
  float64 from those rounded values, so only the kernel's float32 arithmetic differs: ~10 ulps
  (eps_32 = 6e-8) times the same cancellation ratio, well inside 1e-4.
"""

import functools
import math

import numpy as np
import pytest
import warp as wp
from numpy.polynomial import Polynomial as P

from sphwarp.kernels.physics import density as density_kernels
from sphwarp.kernels.physics import velocity_gradient as gradient_kernels
from sphwarp.kernels.physics import eos as eos_kernels
from sphwarp.kernels.physics import momentum_energy as momentum_kernels
from sphwarp.kernels.physics import viscosity
from sphwarp.kernels.device.types import KERNEL_TYPES, real_types
from sphwarp.setup.materials import material_params, resolve_material
from sphwarp.stepping.neighbors import NeighborGrid

DIMENSIONS = [1, 2, 3]
KERNELS = list(KERNEL_TYPES)
TOL = {"float64": 1e-10, "float32": 1e-4}
AV = {"av_alpha": 1.0, "av_beta": 2.0, "av_eta2": 0.01, "cfl": 0.3}
DX = 0.01  # lattice spacing (m)


def assert_close(actual, expected, precision, what, scale=None):
    """max |actual - expected| <= TOL[precision] * scale (default: max |expected|)."""
    actual, expected = np.asarray(actual, dtype=np.float64), np.asarray(expected, dtype=np.float64)
    scale = np.max(np.abs(expected)) if scale is None else scale
    assert scale > 0, f"{what}: reference is identically zero"
    err = np.max(np.abs(actual - expected))
    assert err <= TOL[precision] * scale, f"{what}: max error {err:.3e} = {err / scale:.3e} of {scale:.3e}"


# -- NumPy reference: kernels (docstring of kernels/physics/sph_kernel.py) ------------------------------
def _kernel_pieces(kernel: str, dimension: int):
    """[(q_lo, q_hi, f(q) as a polynomial in q)], and sigma_d for q = r/h."""
    q = P([0.0, 1.0])
    if kernel == "cubic_spline":
        sigma = {1: 2.0 / 3.0, 2: 10.0 / (7.0 * math.pi), 3: 1.0 / math.pi}[dimension]
        return [(0.0, 1.0, 1.0 - 1.5 * q ** 2 + 0.75 * q ** 3), (1.0, 2.0, 0.25 * (2.0 - q) ** 3)], sigma
    u = 0.5 * q  # Dehnen & Aly use u = r/H with H = 2h, and sigma for H^d
    if kernel == "wendland_c2":
        f = (1 - u) ** 3 * (1 + 3 * u) if dimension == 1 else (1 - u) ** 4 * (1 + 4 * u)
        sigma_h = {1: 5.0 / 4.0, 2: 7.0 / math.pi, 3: 21.0 / (2.0 * math.pi)}[dimension]
    else:
        f = (1 - u) ** 5 * (1 + 5 * u + 8 * u ** 2) if dimension == 1 else \
            (1 - u) ** 6 * (1 + 6 * u + 35.0 / 3.0 * u ** 2)
        sigma_h = {1: 3.0 / 2.0, 2: 9.0 / math.pi, 3: 495.0 / (32.0 * math.pi)}[dimension]
    return [(0.0, 2.0, f)], sigma_h / 2.0 ** dimension


def np_kernel(kernel: str, dimension: int, r: np.ndarray, h: np.ndarray):
    """(W, dW/dr) of the docstring formulas; derivatives by NumPy's polynomial algebra."""
    pieces, sigma = _kernel_pieces(kernel, dimension)
    q = r / h
    w, dw = np.zeros_like(q), np.zeros_like(q)
    for lo, hi, f in pieces:
        inside = (q >= lo) & (q < hi)
        w = np.where(inside, f(q), w)
        dw = np.where(inside, f.deriv()(q), dw)
    return sigma / h ** dimension * w, sigma / h ** (dimension + 1) * dw


# -- inputs ---------------------------------------------------------------------------------------
MATERIALS = {
    "ideal_gas": resolve_material("gas", {"base": "ideal_gas"}),
    "aluminium": resolve_material("aluminium", {"base": "aluminium"}),
    "basalt": resolve_material("basalt", {"base": "basalt"}),
    "basalt_murnaghan": resolve_material("basalt_murnaghan", {"base": "basalt", "eos": "murnaghan"}),
    "rubber": resolve_material("rubber", {"base": "rubber"}),
    # with the tension cut-off p_min (kernels/physics/momentum_energy.py ``tension_limited``)
    "basalt_cutoff": resolve_material("basalt_cutoff", {"base": "basalt", "pressure_min": -3e8}),
    "nylon_cutoff": resolve_material("nylon_cutoff", {"base": "nylon", "pressure_min": -2.3e8}),
}


def material_array(names, precision, device):
    return wp.array([material_params(MATERIALS[n], precision) for n in names],
                    dtype=real_types(precision).MaterialParams, device=device)


def sph_params(precision, dimension, kernel="cubic_spline", **overrides):
    p = real_types(precision).SPHParams()
    p.dimension = dimension
    p.kernel_type = KERNEL_TYPES[kernel]
    p.h_factor = 1.3
    for k, v in {**AV, **overrides}.items():
        setattr(p, k, v)
    return p


def random_deviatoric(rng, n, dimension, amplitude):
    """Symmetric traceless 3x3 tensors. Off-diagonal entries with an unused index are zero; the
    unused diagonal entries carry the trace remainder, as uniaxial (1D) and plane (2D) strain
    produce, and couple to nothing since grad W has no component along unused axes."""
    S = np.zeros((n, 3, 3))
    for a in range(dimension):
        for b in range(a + 1, dimension):
            S[:, a, b] = S[:, b, a] = rng.normal(0.0, amplitude, n)
    diag = rng.normal(0.0, amplitude, (n, 3))
    if dimension == 1:
        diag[:, 1] = diag[:, 2] = 0.0
    diag -= diag.mean(axis=1, keepdims=True)
    S[:, [0, 1, 2], [0, 1, 2]] = diag
    return S


class System:
    """Random particles jittered around a lattice, as rounded NumPy arrays and Warp arrays."""

    SHAPES = {1: (9,), 2: (3, 4), 3: (2, 2, 3)}  # n = 9, 12, 12

    def __init__(self, rng, dimension, precision, device, velocity="mixed"):
        T = real_types(precision)
        self.T, self.d, self.precision, self.device = T, dimension, precision, device
        shape = self.SHAPES[dimension]
        grids = np.meshgrid(*[(np.arange(k) - 0.5 * (k - 1)) * DX for k in shape], indexing="ij")
        n = grids[0].size
        x = np.zeros((n, 3))
        for a in range(dimension):
            x[:, a] = grids[a].ravel() + rng.uniform(-0.2, 0.2, n) * DX
        v = np.zeros((n, 3))
        if velocity == "mixed":  # compression plus noise: both approaching and receding pairs
            v[:, :dimension] = -5000.0 * x[:, :dimension] + rng.normal(0.0, 50.0, (n, dimension))
        elif velocity == "expanding":  # homologous expansion: every pair recedes
            v[:, :dimension] = 5000.0 * x[:, :dimension]
        rho0 = MATERIALS["basalt"].rho0
        self.n = n
        self.material_names = ["basalt", "aluminium"]
        fields = {
            "x": x, "v": v,
            "h": rng.uniform(1.1, 1.5, n) * DX,
            "mass": rho0 * DX ** dimension * rng.uniform(0.8, 1.2, n),
            "rho": rho0 * rng.uniform(0.9, 1.1, n),
            "e": rng.uniform(1e4, 1e6, n),
            "c": rng.uniform(2000.0, 4000.0, n),
            "p": rng.uniform(-0.5e9, 2.0e9, n),
            "S": random_deviatoric(rng, n, dimension, 2e8),
            "damage": np.where(rng.random(n) < 0.3, rng.choice([0.0, 1.0], n), rng.random(n)),
        }
        # Round to the kernel precision once: the reference sees exactly the kernel's inputs.
        for k, val in fields.items():
            setattr(self, k, val.astype(T.np_dtype).astype(np.float64))
        self.material_id = rng.integers(0, 2, n).astype(np.int32)
        self.h_max = float(self.h.max())
        self._rng = rng

    def set(self, **fields):
        for k, val in fields.items():
            setattr(self, k, np.asarray(val, dtype=np.float64).astype(self.T.np_dtype).astype(np.float64))

    def arr(self, name):
        T, val = self.T, getattr(self, name)
        dtype = {1: T.Real, 2: T.vec3, 3: T.mat33}[val.ndim]
        return wp.array(val.astype(T.np_dtype), dtype=dtype, device=self.device)

    def grid(self, neighbors="grid", lanes=1):
        """(NeighborGrid built on x, x, the pair loops' neighbour arguments by name).
        "skin": a Verlet list (skin 0.5 h_max) built at positions displaced by up to a fifth of
        the skin, then used at x, with the grid rebuilt at x (as steps after a list build).
        ``lanes``: the list's layout for list kernels with that many threads per row."""
        x = self.arr("x")
        skin = 0.5 * self.h_max if neighbors == "skin" else 0.0
        g = NeighborGrid(self.d, 2.0 * self.h_max + skin, 8, self.n, self.precision, self.device,
                         list_capacity=0 if neighbors == "grid" else self.n, skin=skin, lanes=lanes)
        args = {"grid": g.cells}
        if neighbors == "skin":
            shift = np.zeros((self.n, 3))
            shift[:, :self.d] = self._rng.uniform(-1.0, 1.0, (self.n, self.d)) * 0.2 * skin / np.sqrt(self.d)
            x_old = wp.array((self.x + shift).astype(self.T.np_dtype), dtype=self.T.vec3, device=self.device)
            g.build(x_old)
            g.build_list(x_old, self.arr("h"), self.h_max_array())
            g.build(x)  # the grid follows every step; the list is kept
            g.build_list(x, self.arr("h"), self.h_max_array())  # not stale: must not rebuild
            assert g.list_builds() == 1
            args.update(g.list_args())
            return g, x, args
        g.build(x)
        if neighbors != "grid":
            g.build_list(x, self.arr("h"), self.h_max_array())
            if neighbors == "short":  # room for fewer than the largest count: those particles scan
                counts = g.counts()
                # the capacity is a multiple of the lanes (NeighborGrid._allocate): the largest one
                # below the largest count, so that some rows overflow; rows that fit exist where a
                # multiple of the lanes lies in [smallest, largest) count (always for one lane; not
                # for 4 lanes and counts 9 to 11, or 8 lanes and counts up to 5 in 1D, where every
                # row overflows and the kernels read the grid for all of them)
                room = lanes * ((int(counts.max()) - 1) // lanes)
                if room == 0:
                    pytest.skip(f"{lanes} lanes need room for {lanes} entries a row; no row here has more "
                                f"than {counts.max()}, so none can overflow")
                g._allocate(room)
                g.build_list(x, self.arr("h"), self.h_max_array())
                assert g.capacity == room and (counts > room).any()
                assert (counts <= room).any() == (room >= counts.min())
            args.update(g.list_args())
        return g, x, args

    def out(self, kind):
        T = self.T
        return wp.zeros(self.n, dtype={"scalar": T.Real, "vector": T.vec3, "tensor": T.mat33}[kind],
                        device=self.device)

    def h_max_array(self):
        return wp.array([self.h_max], dtype=self.T.Real, device=self.device)

    def stress(self):
        """sigma = -p I + S (no damage), for the momentum tests."""
        return self.S - self.p[:, None, None] * np.eye(3)

    # -- the NumPy all-pairs geometry ------------------------------------------------------------
    def pairs(self, kernel="cubic_spline"):
        """r_ij = x_i - x_j, r, h_ij, the neighbour mask (r < 2 h_ij), W_ij and grad_i W_ij."""
        rij = self.x[:, None, :] - self.x[None, :, :]
        r = np.linalg.norm(rij, axis=2)
        hij = 0.5 * (self.h[:, None] + self.h[None, :])
        within = r < 2.0 * hij
        w, dw = np_kernel(kernel, self.d, r, hij)
        w = np.where(within, w, 0.0)
        others = within & ~np.eye(self.n, dtype=bool)
        with np.errstate(invalid="ignore", divide="ignore"):
            grad = np.where(others[:, :, None], (dw / r)[:, :, None] * rij, 0.0)
        return {"rij": rij, "r": r, "hij": hij, "within": within, "others": others, "w": w, "grad": grad}


@pytest.fixture(params=DIMENSIONS, ids=lambda d: f"{d}d")
def dimension(request):
    return request.param


@pytest.fixture(params=["grid", "list", "short", "skin"])
def neighbors(request):
    """How the pair loops find neighbours: grid scan, stored list, list too short for some,
    a Verlet list built a little earlier (see System.grid)."""
    return request.param


def test_systems_have_neighbours(rng, dimension):
    s = System(rng, dimension, "float64", "cpu")
    nb = s.pairs()["others"].sum(axis=1)
    assert s.n >= 7 and nb.min() >= 2, nb
    # ...and some pairs fall outside the support, so the cut-off is exercised too.
    assert (~s.pairs()["within"]).any()


# -- density.py ---------------------------------------------------------------------------------
@pytest.mark.parametrize("kernel", KERNELS)
def test_summation_density(rng, dimension, precision, device, kernel, launch):
    s = System(rng, dimension, precision, device)
    D = density_kernels.build(precision)
    g, x, _ = s.grid()
    rho = s.out("scalar")
    launch(D.summation_density, s.n, device, grid=g.cells, x=x, mass=s.arr("mass"), h=s.arr("h"),
           h_max=s.h_max_array(), p=sph_params(precision, dimension, kernel), rho=rho)
    # rho_i = sum_j m_j W(r_ij, h_ij), self term included.
    ref = s.pairs(kernel)["w"] @ s.mass
    assert_close(rho.numpy(), ref, precision, "rho")


def capacity_of(nb: dict) -> int:
    """The neighbour list's capacity among System.grid's arguments (0: none)."""
    return int(nb.get("nbr_capacity", 0))


def run_velocity_gradient(s: System, launch, kernel="cubic_spline", corrected=0, neighbors="grid", planes=None,
                          specialise=None):
    """The velocity-gradient kernels (``gradient_kernels(precision, **specialise)``, the general
    build by default) in their launch order."""
    specialise = specialise or {}
    g, x, nb = s.grid(neighbors, lanes=specialise.get("lanes", 1))
    if planes is not None:
        nb = dict(nb, planes=planes)
    grad_v, drho = s.out("tensor"), s.out("scalar")
    args = dict(nb, x=x, v=s.arr("v"), mass=s.arr("mass"), rho=s.arr("rho"), h=s.arr("h"), h_max=s.h_max_array(),
                corrected=corrected, p=sph_params(s.precision, s.d, kernel), grad_v=grad_v, drho_dt=drho,
                correction=s.out("tensor"),  # also the list and scan kernels' scratch for the image kernel
                packed=wp.zeros(2 * s.n, dtype=gradient_kernels.gradient_kernels(s.precision).vec4, device=s.device))
    for k, lanes in gradient_kernels.gradient_kernels(s.precision, **specialise).sequence(capacity_of(nb)):
        launch(k, lanes * s.n, s.device, **args)
    return grad_v.numpy().astype(np.float64), drho.numpy().astype(np.float64)


@pytest.mark.parametrize("kernel", KERNELS)
def test_velocity_gradient(rng, dimension, precision, device, kernel, neighbors, launch):
    s = System(rng, dimension, precision, device)
    L_w, drho = run_velocity_gradient(s, launch, kernel, neighbors=neighbors)
    pr = s.pairs(kernel)
    vol = s.mass / s.rho
    # L_i^{ab} = sum_j (m_j / rho_j) (v_j - v_i)^a (grad_i W_ij)^b
    vji = s.v[None, :, :] - s.v[:, None, :]
    L = np.einsum("j,ija,ijb->iab", vol, vji, pr["grad"])
    # d rho_i / dt = rho_i sum_j (m_j / rho_j) (v_i - v_j) . grad_i W_ij  (the second form)
    rate = s.rho * np.einsum("j,ija,ija->i", vol, -vji, pr["grad"])
    assert_close(L_w, L, precision, "grad v")
    assert_close(drho, rate, precision, "drho/dt")
    # Unused dimensions stay zero, exactly.
    assert np.all(L_w[:, dimension:, :] == 0.0) and np.all(L_w[:, :, dimension:] == 0.0)
    # A compressing flow: the trace is negative on average (sanity of the sign convention).
    assert np.mean(np.trace(L, axis1=1, axis2=2)) < 0.0


def test_corrected_velocity_gradient(rng, dimension, precision, device, neighbors, launch):
    """corrected: L_i M_i^-1 with M_i = sum_j (m_j/rho_j) (x_j - x_i) (x) grad_i W_ij (unused
    diagonal entries of M set to 1, so it is invertible in 1D and 2D)."""
    s = System(rng, dimension, precision, device)
    L_w, drho = run_velocity_gradient(s, launch, corrected=1, neighbors=neighbors)
    pr = s.pairs()
    vol = s.mass / s.rho
    L = np.einsum("j,ija,ijb->iab", vol, s.v[None, :, :] - s.v[:, None, :], pr["grad"])
    M = np.einsum("j,ija,ijb->iab", vol, -pr["rij"], pr["grad"])
    for k in range(dimension, 3):
        M[:, k, k] = 1.0
    ref = L @ np.linalg.inv(M)
    assert_close(L_w, ref, precision, "corrected grad v")
    assert_close(drho, -s.rho * np.trace(ref, axis1=1, axis2=2), precision, "corrected drho/dt")


def test_corrected_velocity_gradient_exact_for_linear_fields(rng, dimension, precision, device, launch):
    """The correction makes L exact for v = G x (first-order consistency), even at the edges of
    this small cluster, where the uncorrected sum is far off."""
    s = System(rng, dimension, precision, device)
    G = np.zeros((3, 3))
    G[:dimension, :dimension] = rng.normal(0.0, 1000.0, (dimension, dimension))
    s.set(v=s.x @ G.T + rng.normal(0.0, 1.0, 3) * np.array([1.0] * dimension + [0.0] * (3 - dimension)))
    L_w, _ = run_velocity_gradient(s, launch, corrected=1)
    # Exact up to round-off in x_j - x_i and in M^-1 (float32: eps_32 |x| / dx ~ 1e-6 of G,
    # amplified by the condition number of M at the cluster's edges).
    tol = {"float64": 1e-10, "float32": 1e-3}[precision]
    assert np.max(np.abs(L_w - G)) <= tol * np.max(np.abs(G)), np.max(np.abs(L_w - G))
    L_plain, _ = run_velocity_gradient(s, launch, corrected=0)
    assert np.max(np.abs(L_plain - G)) > 0.1 * np.max(np.abs(G))


@pytest.mark.parametrize("corrected", [0, 1])
def test_velocity_gradient_mirror_plane_equals_explicit_images(rng, dimension, precision, device, corrected, launch):
    """The velocity-gradient kernel's mirror-image loop (kernels/physics/velocity_gradient.py; symmetry planes of
    kernels/physics/boundary.py): with a plane n.x = x_min - 0.3 dx, L_i and drho_i/dt (corrected: L_i B_i,
    so the images enter M_i's sums too; B_i is not compared on its own) are what the kernel gives
    without the plane on the system doubled by
    explicit images (x' = P x, v' = P v, scalars copied), each particle's own image included.
    Same tolerance as the pair tests (the sums differ in order)."""
    s = System(rng, dimension, precision, device)
    planes, Pm, s2 = plane_and_images(rng, s)
    n = s.n
    L_plane, drho_plane = run_velocity_gradient(s, launch, corrected=corrected, planes=planes)
    L_both, drho_both = run_velocity_gradient(s2, launch, corrected=corrected)
    assert_close(L_plane, L_both[:n], precision, "grad v with a plane vs explicit images")
    assert_close(drho_plane, drho_both[:n], precision, "drho/dt with a plane vs explicit images")
    # ...and the images' own gradients are the mirror of the originals' (a check of the reference)
    assert_close(np.einsum("ab,ibc,cd->iad", Pm, L_both[:n], Pm), L_both[n:], precision, "mirrored grad v")
    # the plane matters: without it the gradients differ
    L_free, _ = run_velocity_gradient(s, launch, corrected=corrected)
    assert np.abs(L_free - L_plane).max() > 0.01 * np.abs(L_both[:n]).max()


# -- eos.py -------------------------------------------------------------------------------------
def np_pressure(m, rho, e):
    """p(rho, e) in float64 from the formulas of the docstrings of kernels/physics/eos/."""
    r0 = m.rho0
    if m.eos == "ideal_gas":
        return (m.gamma - 1.0) * rho * e
    if m.eos == "mie_gruneisen":
        eta = 1.0 - r0 / rho
        k0 = r0 * m.c0 ** 2
        p_h = k0 * eta / (1.0 - m.s * eta) ** 2 if eta >= 0.0 else k0 * eta
        e_h = p_h * eta / (2.0 * r0)
        return p_h + m.gamma0 * r0 * (e - e_h)
    if m.eos == "tillotson":
        # Benz & Asphaug (1999) eqs. A1-A3: eta = rho/rho0, mu = eta - 1.
        a, b, A, B, E0 = m.tillotson_a, m.tillotson_b, m.tillotson_A, m.tillotson_B, m.tillotson_E0
        eta = rho / r0
        mu = eta - 1.0
        omega = e / (E0 * eta ** 2) + 1.0
        p_c = (a + b / omega) * rho * e + A * mu + B * mu ** 2
        z = r0 / rho - 1.0
        p_e = a * rho * e + (b * rho * e / omega + A * mu * math.exp(-m.tillotson_beta * z)) * math.exp(
            -m.tillotson_alpha * z ** 2)
        if rho >= r0 or e <= m.tillotson_E_iv:
            return p_c
        if e >= m.tillotson_E_cv:
            return p_e
        return ((e - m.tillotson_E_iv) * p_e + (m.tillotson_E_cv - e) * p_c) / (
            m.tillotson_E_cv - m.tillotson_E_iv)
    if m.eos == "murnaghan":
        return m.murnaghan_K0 / m.murnaghan_n * ((rho / r0) ** m.murnaghan_n - 1.0)
    assert m.eos == "linear"
    return m.bulk_modulus * (rho / r0 - 1.0)


def fd4(f, x, step):
    """Fourth-order central difference f'(x): truncation ~ step^4 f^(5) / 30."""
    return (8.0 * (f(x + step) - f(x - step)) - (f(x + 2 * step) - f(x - 2 * step))) / (12.0 * step)


def fd6(f, x, step):
    """Richardson extrapolation of fd4 with steps h and h/2: sixth order, so with h = 1e-3 x the
    truncation (~h^6) and the round-off (~eps/h ~ 1e-13) are both far below 1e-10."""
    return (16.0 * fd4(f, x, 0.5 * step) - fd4(f, x, step)) / 15.0


def np_eos(m, rho, e):
    """(p, c^2 before the floor, c^2 floor, magnitude scales of p and c^2) from NumPy FD:
    c^2 = (dp/drho)_e + p / rho^2 (dp/de)_rho."""
    p = np_pressure(m, rho, e)
    dp_drho = fd6(lambda r: np_pressure(m, r, e), rho, 1e-3 * rho)
    dp_de = fd6(lambda x: np_pressure(m, rho, x), e, 1e-3 * e if e > 0 else 1e-3)
    c2 = dp_drho + p / rho ** 2 * dp_de
    k_ref = {"tillotson": m.tillotson_A, "ideal_gas": 0.0}.get(m.eos, m.bulk_modulus)
    floor = eos_kernels.C2_FLOOR * k_ref / m.rho0
    # How far p and c^2 move when their inputs move by a relative epsilon: the natural scale of
    # their round-off (the terms of p are of order rho dp/drho and e dp/de, not of order p).
    p_scale = abs(p) + rho * abs(dp_drho) + e * abs(dp_de)
    c2_scale = abs(dp_drho) + abs(p * dp_de) / rho ** 2 + floor
    return p, c2, floor, p_scale, c2_scale


#: (material, rho / rho0, e in J/kg, what the state exercises)
EOS_STATES = {
    "ideal_gas": ("ideal_gas", 1.3, 2.5e5),
    "mie_gruneisen_compression": ("aluminium", 1.15, 2e5),
    "mie_gruneisen_tension": ("aluminium", 0.93, 5e4),
    "tillotson_compressed": ("basalt", 1.1, 2e6),
    "tillotson_compressed_hot": ("basalt", 1.05, 3e7),  # rho > rho0: p_c even above E_cv
    "tillotson_cold_expanded": ("basalt", 0.9, 1e6),  # e < E_iv: p_c
    "tillotson_expanded_hot": ("basalt", 0.8, 4e7),  # e > E_cv: p_e
    "tillotson_intermediate": ("basalt", 0.85, 1e7),  # E_iv < e < E_cv: blend of p_c and p_e
    "tillotson_sound_speed_floor": ("basalt", 0.45, 1e3),  # dp/drho < 0: c^2 floored
    "murnaghan_compression": ("basalt_murnaghan", 1.08, 1e5),
    "murnaghan_tension": ("basalt_murnaghan", 0.95, 1e5),
    "linear_compression": ("rubber", 1.02, 0.0),
    "linear_tension": ("rubber", 0.97, 0.0),
}


@pytest.mark.parametrize("state", list(EOS_STATES))
def test_equation_of_state(state, precision, device, launch):
    name, rho_factor, e = EOS_STATES[state]
    m = MATERIALS[name]
    T = real_types(precision)
    rho = float(np.array(rho_factor * m.rho0, dtype=T.np_dtype))
    e = float(np.array(e, dtype=T.np_dtype))
    # Each state lies where its label says (and away from branch edges: the FD steps stay inside).
    if name == "basalt":
        expanded = rho < m.rho0 and e > m.tillotson_E_iv
        branch = "p_e" if expanded and e >= m.tillotson_E_cv else "blend" if expanded else "p_c"
        assert branch == {"tillotson_expanded_hot": "p_e", "tillotson_intermediate": "blend"}.get(state, "p_c")
    ids = np.zeros(1, dtype=np.int32)
    pressure = wp.zeros(1, dtype=T.Real, device=device)
    sound = wp.zeros(1, dtype=T.Real, device=device)
    launch(eos_kernels.build(precision).equation_of_state, 1, device, material_id=wp.array(ids, device=device),
           materials=material_array([name], precision, device), rho=wp.array([rho], dtype=T.Real, device=device),
           e=wp.array([e], dtype=T.Real, device=device), pressure=pressure, sound_speed=sound)
    p_ref, c2_raw, floor, p_scale, c2_scale = np_eos(m, rho, e)
    if state.endswith("floor"):
        assert c2_raw < floor
    else:
        assert c2_raw > floor
    if state.endswith("tension"):
        assert p_ref < 0.0
    c2_ref = max(c2_raw, floor)
    p_w, c_w = float(pressure.numpy()[0]), float(sound.numpy()[0])
    assert abs(p_w - p_ref) <= TOL[precision] * p_scale, (state, p_w, p_ref, abs(p_w - p_ref) / p_scale)
    # c compared through c^2 (the sixth-order FD is good to ~1e-13 of c2_scale in float64).
    assert abs(c_w ** 2 - c2_ref) <= TOL[precision] * c2_scale, (state, c_w ** 2, c2_ref,
                                                                abs(c_w ** 2 - c2_ref) / c2_scale)
    # The closed forms quoted in the docstring, where it gives one.
    if name == "ideal_gas":
        assert c2_ref == pytest.approx(m.gamma * (m.gamma - 1.0) * e, rel=1e-9, abs=0.0)
    if name == "basalt_murnaghan":
        c2_murnaghan = m.murnaghan_K0 / m.rho0 * (rho / m.rho0) ** (m.murnaghan_n - 1)
        assert c2_ref == pytest.approx(c2_murnaghan, rel=1e-9, abs=0.0)
    if name == "rubber":
        assert c2_ref == pytest.approx(m.bulk_modulus / m.rho0, rel=1e-9, abs=0.0)


# -- momentum_energy.py -------------------------------------------------------------------------
def test_effective_stress(rng, precision, device, launch):
    T = real_types(precision)
    n = 12
    s = System(rng, 3, precision, device)
    # Tension and compression, each intact, partly and fully damaged, then random states.
    p = np.concatenate([[-1e9, 1e9, 0.0, -2e9, -3e8, 2e9], rng.uniform(-1e9, 1e9, n - 6)])
    damage = np.concatenate([[0.0, 1.0, 0.5, 1.0, 0.5, 0.25], rng.uniform(0.0, 1.0, n - 6)])
    s.set(p=p, damage=damage)
    p, damage = s.p, s.damage
    out, term = s.out("tensor"), s.out("tensor")
    Bm = np.eye(3) + 0.2 * rng.uniform(-1.0, 1.0, (s.n, 3, 3))
    Bm = Bm.astype(T.np_dtype).astype(np.float64)
    launch(momentum_kernels.build(precision).effective_stress, n, device,
           material_id=wp.array(s.material_id, dtype=wp.int32, device=device),
           materials=material_array(s.material_names, precision, device), pressure=s.arr("p"),
           deviatoric_stress=s.arr("S"), damage=s.arr("damage"), rho=s.arr("rho"),
           correction=wp.array(Bm.astype(T.np_dtype), dtype=T.mat33, device=device), corrected=1,
           stress=out, stress_term=term)
    # sigma = -p' I + (1 - D) S, p' = (1 - D) p in tension, p' = p in compression.
    p_eff = np.where(p < 0.0, (1.0 - damage) * p, p)
    ref = (1.0 - damage)[:, None, None] * s.S - p_eff[:, None, None] * np.eye(3)
    sigma = out.numpy()
    assert_close(sigma, ref, precision, "sigma")
    # The pair loop's factor sigma / rho^2 B (corrected; B = I otherwise).
    assert_close(term.numpy(), ref / s.rho[:, None, None] ** 2 @ Bm, precision, "sigma/rho^2 B")
    # Fully damaged: no tension and no shear left; compression survives.
    full = damage == 1.0
    assert np.all(sigma[full & (p < 0)] == 0.0)
    np.testing.assert_allclose(sigma[full & (p > 0)], -p[full & (p > 0), None, None] * np.eye(3), rtol=1e-6)


def np_carried_stress(p, S, damage, p_min=None):
    """NumPy of kernels/physics/momentum_energy.py ``carried_stress``: with p_t = max(p, p_min)
    (p_min per particle, < 0; None or 0: no cut-off), p' = (1 - D) p_t in tension, p_t in
    compression; S' = (1 - D) S (Benz & Asphaug 1994)."""
    if p_min is not None:
        p = np.where((p_min < 0.0) & (p < p_min), p_min, p)
    return np.where(p < 0.0, (1.0 - damage) * p, p), (1.0 - damage)[:, None, None] * S


def output_stress_of(s: System, launch):
    """(p', S') of ``output_stress`` on the system's p, S and damage, and the material ids and
    materials it read (Warp arrays)."""
    mid = wp.array(s.material_id, dtype=wp.int32, device=s.device)
    mats = material_array(s.material_names, s.precision, s.device)
    p_out, S_out = wp.zeros(s.n, dtype=s.T.Real, device=s.device), s.out("tensor")
    launch(momentum_kernels.build(s.precision).output_stress, s.n, s.device, material_id=mid, materials=mats,
           pressure=s.arr("p"), deviatoric_stress=s.arr("S"), damage=s.arr("damage"), carried_pressure=p_out,
           carried_deviator=S_out)
    return p_out, S_out, mid, mats


def test_output_stress(rng, precision, device, launch):
    """The outputs' pressure and deviator (``output_stress``) are the momentum equation's
    carried stress: the NumPy brute force to round-off in each precision, exactly -p' I + S'
    of ``effective_stress``, and no tension nor shear where the material is fully damaged."""
    T = real_types(precision)
    s = System(rng, 3, precision, device)
    n = s.n
    p = np.concatenate([[-6.7e9, -1e9, 1e9, -2e9, 0.0], rng.uniform(-1e9, 2e9, n - 5)])
    damage = np.concatenate([[1.0, 1.0, 1.0, 0.5, 0.3], s.damage[5:]])
    s.set(p=p, damage=damage)
    Me = momentum_kernels.build(precision)
    p_out, S_out, mid, mats = output_stress_of(s, launch)
    p_ref, S_ref = np_carried_stress(s.p, s.S, s.damage)
    assert_close(p_out.numpy(), p_ref, precision, "p'")
    assert_close(S_out.numpy(), S_ref, precision, "S'")
    # The same function as the momentum equation's sigma: to the bit on the CPU; on CUDA the
    # compiler may fuse (1 - D) p into the subtraction (one rounding fewer): 2 ulp of |sigma|.
    sigma, term = s.out("tensor"), s.out("tensor")
    launch(Me.effective_stress, n, device, material_id=mid, materials=mats, pressure=s.arr("p"),
           deviatoric_stress=s.arr("S"), damage=s.arr("damage"), rho=s.arr("rho"),
           correction=wp.zeros(n, dtype=T.mat33, device=device), corrected=0, stress=sigma, stress_term=term)
    eye = np.eye(3, dtype=T.np_dtype)
    want = S_out.numpy() - p_out.numpy()[:, None, None] * eye
    if wp.get_device(device).is_cuda:
        np.testing.assert_allclose(sigma.numpy(), want, rtol=2 * np.finfo(T.np_dtype).eps, atol=0)
    else:
        np.testing.assert_array_equal(sigma.numpy(), want)
    # Fully damaged rubble carries compression only: the -6.7 GPa of its EOS is gone.
    full = s.damage == 1.0
    assert np.all(p_out.numpy()[full & (s.p < 0)] == 0.0) and np.all(S_out.numpy()[full] == 0.0)
    assert np.all(p_out.numpy()[full & (s.p > 0)] == s.p[full & (s.p > 0)].astype(T.np_dtype))


def test_tension_cutoff_stress(rng, precision, device, launch):
    """The tension cut-off p_min (material ``pressure_min``): the carried pressure is
    (1 - D) max(p, p_min) in tension and p in compression, in the momentum equation's sigma
    (``effective_stress``) and in the outputs (``output_stress``), against NumPy on two materials
    with different cut-offs (basalt -300 MPa, nylon -230 MPa); an intact particle beyond the
    cut-off carries p_min exactly, and a material without a cut-off (aluminium) its EOS tension."""
    T = real_types(precision)
    s = System(rng, 3, precision, device)
    n = s.n
    s.material_names = ["basalt_cutoff", "nylon_cutoff", "aluminium"]
    s.material_id = (np.arange(n) % 3).astype(np.int32)
    p_min = np.array([MATERIALS[name].pressure_min for name in s.material_names])[s.material_id]
    p_min = p_min.astype(T.np_dtype).astype(np.float64)  # the device struct's value
    # beyond, at and short of each cut-off, compression, each intact, half and fully damaged
    p = np.array([-4.6e9, -4.6e9, -4.6e9, -3e8, -2.3e8, -2e8, -2.5e8, -1e8, 1e9, -6e9, -6e9, -6e9])
    damage = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 1.0, 1.0, 0.5, 0.0])
    s.set(p=p, damage=damage)
    Me = momentum_kernels.build(precision)
    p_out, S_out, mid, mats = output_stress_of(s, launch)
    p_ref, S_ref = np_carried_stress(s.p, s.S, s.damage, p_min)
    assert_close(p_out.numpy(), p_ref, precision, "p'")
    assert_close(S_out.numpy(), S_ref, precision, "S'")
    got = p_out.numpy().astype(np.float64)
    held = (p_min < 0.0) & (s.p <= p_min) & (s.damage == 0.0)
    assert held.sum() == 4 and np.all(got[held] == p_min[held])  # exactly the cut-off
    assert got[9] == 0.0 and got[10] == pytest.approx(0.5 * p_min[10], rel=1e-6)  # damage after the cut-off
    assert got[11] == s.p[11]  # aluminium: no cut-off, the EOS tension
    sigma, term = s.out("tensor"), s.out("tensor")
    launch(Me.effective_stress, n, device, material_id=mid, materials=mats, pressure=s.arr("p"),
           deviatoric_stress=s.arr("S"), damage=s.arr("damage"), rho=s.arr("rho"),
           correction=wp.zeros(n, dtype=T.mat33, device=device), corrected=0, stress=sigma, stress_term=term)
    assert_close(sigma.numpy(), S_ref - p_ref[:, None, None] * np.eye(3), precision, "sigma")


def np_momentum_energy(s: System, sigma, kernel="cubic_spline", alpha=1.0, beta=2.0, eta2=0.01, cfl=0.3,
                       switch=None):
    """NumPy all pairs from the kernels/physics/momentum_energy.py docstring; ``switch`` (f per
    particle) scales Pi_ij by (f_i + f_j)/2 (the viscosity switch of kernels/physics/viscosity.py).
    Returns accel, de/dt, dt_signal, the pair forces F_ij = A_ij grad_i W_ij and max_j |mu_ij|."""
    pr = s.pairs(kernel)
    rij, r, hij, others, grad = pr["rij"], pr["r"], pr["hij"], pr["others"], pr["grad"]
    vij = s.v[:, None, :] - s.v[None, :, :]
    vr = np.einsum("ija,ija->ij", vij, rij)
    approaching = others & (vr < 0.0)
    mu = np.where(approaching, hij * vr / (r ** 2 + eta2 * hij ** 2), 0.0)
    cbar = 0.5 * (s.c[:, None] + s.c[None, :])
    rhobar = 0.5 * (s.rho[:, None] + s.rho[None, :])
    Pi = np.where(approaching, (-alpha * cbar * mu + beta * mu ** 2) / rhobar, 0.0)
    if switch is not None:
        Pi = Pi * 0.5 * (switch[:, None] + switch[None, :])
    s_rho2 = sigma / s.rho[:, None, None] ** 2
    A = s_rho2[:, None] + s_rho2[None, :] - Pi[:, :, None, None] * np.eye(3)
    F = np.einsum("ijab,ijb->ija", A, grad)
    accel = np.einsum("j,ija->ia", s.mass, F)
    de = -0.5 * np.einsum("j,ija,ija->i", s.mass, vij, F)
    G = np.array([MATERIALS[s.material_names[k]].shear_modulus for k in s.material_id])
    c_long = np.sqrt(s.c ** 2 + 4.0 * G / (3.0 * s.rho))
    mu_max = np.max(np.abs(mu), axis=1)
    dt_cfl = s.h / (c_long + 0.6 * (alpha * c_long + beta * mu_max))
    a_mag = np.linalg.norm(accel, axis=1)
    with np.errstate(divide="ignore"):
        dt_force = np.where(a_mag > 0, np.sqrt(s.h / a_mag), np.inf)
    dt_i = cfl * np.minimum(dt_cfl, dt_force)
    return {"accel": accel, "de": de, "dt": dt_i.min(), "F": F, "Pi": Pi, "approaching": approaching,
            "dt_cfl": dt_cfl, "dt_force": dt_force}


def stress_term(s: System, sigma, correction=None):
    """The momentum kernel's per-particle input sigma/rho^2 [B] (effective_stress writes it)."""
    t = sigma / s.rho[:, None, None] ** 2
    if correction is not None:
        t = t @ correction
    return wp.array(t.astype(s.T.np_dtype), dtype=s.T.mat33, device=s.device)


def run_momentum_energy(s: System, sigma, launch, kernel="cubic_spline", neighbors="grid", correction=None,
                        art=None, hourglass=None, planes=None, specialise=None, xsph=None, extra=None, **av):
    """The momentum-energy kernels on ``s`` (``pair_kernels(precision, **specialise)``, the general
    build by default, in their launch order); with ``correction`` (B per particle), the corrected
    form; with ``art`` (a dict of R, spacing, offset per particle and the exponent n), artificial
    stress; with ``hourglass`` (zeta, L per particle), the hourglass viscosity; with ``xsph`` (epsilon),
    the XSPH velocity, put in ``extra["xsph_velocity"]``; with ``planes`` and ``extra``, the wall
    friction's bound mu a_n n in ``extra["friction_push"]``."""
    T = s.T
    specialise = specialise or {}
    g, x, nb = s.grid(neighbors, lanes=specialise.get("lanes", 1))
    if planes is not None:
        nb = dict(nb, planes=planes)
    if hourglass is not None:
        nb = dict(nb, hourglass=hourglass[0],
                  hg_grad_v=wp.array(hourglass[1].astype(T.np_dtype), dtype=T.mat33, device=s.device))
    if xsph is not None:
        nb = dict(nb, xsph=xsph, xsph_velocity=s.out("vector"))
    if av.pop("av_switch_on", False):
        nb = dict(nb, av_switch=1)
    if art is not None:
        nb = dict(nb, use_art_stress=1, art_n=art["n"],
                  art_stress=wp.array(art["R"].astype(T.np_dtype), dtype=T.mat33, device=s.device),
                  spacing=wp.array(art["spacing"].astype(T.np_dtype), dtype=T.Real, device=s.device),
                  art_offset=wp.array(art["offset"].astype(T.np_dtype), dtype=T.Real, device=s.device))
    accel, de = s.out("vector"), s.out("scalar")
    dt_signal = wp.array([1e30], dtype=T.Real, device=s.device)
    args = dict(nb, x=x, v=s.arr("v"), mass=s.arr("mass"), rho=s.arr("rho"), h=s.arr("h"), h_max=s.h_max_array(),
                sound_speed=s.arr("c"), stress_term=stress_term(s, sigma, correction),
                material_id=wp.array(s.material_id, device=s.device),
                materials=material_array(s.material_names, s.precision, s.device),
                corrected=int(correction is not None), p=sph_params(s.precision, s.d, kernel, **av), accel=accel,
                de_dt=de, mu_signal=s.out("scalar"), dt_signal=dt_signal)
    if planes is not None and extra is not None:
        args["friction_push"] = s.out("vector")
    kernels = momentum_kernels.pair_kernels(s.precision, **specialise)
    args["packed"] = wp.zeros(s.n * kernels.row, dtype=kernels.vec4, device=s.device)
    for k, lanes in kernels.sequence(capacity_of(nb)):
        launch(k, lanes * s.n, s.device, **args)
    if extra is not None and xsph is not None:
        extra["xsph_velocity"] = nb["xsph_velocity"].numpy().astype(np.float64)
    if "friction_push" in args:
        extra["friction_push"] = args["friction_push"].numpy().astype(np.float64)
    return accel.numpy().astype(np.float64), de.numpy().astype(np.float64), float(dt_signal.numpy()[0])


def check_conservation(s: System, ref, accel, de, precision):
    """sum_i m_i a_i = 0 and sum_i m_i (v_i . a_i + de_i/dt) = 0 to round-off.

    Each pair term enters twice with opposite signs, so the sums vanish identically; what is
    left is round-off, bounded by a few ulps times the sum of the magnitudes of the pair terms
    (not of the per-particle totals, which already cancel): 1e-12 of that in float64 and 1e-5
    in float32 (n^2 ~ 150 terms of ~eps_32 each)."""
    tol = {"float64": 1e-12, "float32": 1e-5}[precision]
    pair_mag = np.einsum("i,j,ij->", s.mass, s.mass, np.linalg.norm(ref["F"], axis=2))
    momentum = np.einsum("i,ia->a", s.mass, accel)
    assert np.max(np.abs(momentum)) <= tol * pair_mag, (momentum, pair_mag)
    vmax = np.max(np.linalg.norm(s.v, axis=1))
    energy = np.sum(s.mass * (np.einsum("ia,ia->i", s.v, accel) + de))
    assert abs(energy) <= tol * 2.0 * vmax * pair_mag, (energy, vmax * pair_mag)
    # ...and the semi-discrete identity holds exactly in the reference itself.
    assert np.max(np.abs(np.einsum("i,ia->a", s.mass, ref["accel"]))) <= 1e-13 * pair_mag


def check_with_extra_pair_force(s: System, ref, extra, accel, de, precision, what):
    """The kernel's accel and de/dt equal the reference's plus an extra pair force F_ij (per unit
    m_i m_j) whose work enters de/dt like the viscosity's (-1/2 m_j v_ij . F_ij); momentum and
    energy stay conserved."""
    vij = s.v[:, None, :] - s.v[None, :, :]
    want_a = ref["accel"] + np.einsum("j,ija->ia", s.mass, extra)
    want_de = ref["de"] - 0.5 * np.einsum("j,ija,ija->i", s.mass, vij, extra)
    assert_close(accel, want_a, precision, f"accel with {what}")
    assert_close(de, want_de, precision, f"de/dt with {what}")
    check_conservation(s, dict(ref, F=ref["F"] + extra, accel=want_a), accel, de, precision)


@pytest.mark.parametrize("kernel", KERNELS)
def test_momentum_energy(rng, dimension, precision, device, kernel, neighbors, launch):
    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    accel, de, dt = run_momentum_energy(s, sigma, launch, kernel, neighbors)
    ref = np_momentum_energy(s, sigma, kernel)
    # The artificial viscosity is active on some pairs and off on others.
    assert ref["approaching"].any() and (s.pairs(kernel)["others"] & ~ref["approaching"]).any()
    assert_close(accel, ref["accel"], precision, "accel")
    assert_close(de, ref["de"], precision, "de/dt")
    assert dt == pytest.approx(ref["dt"], rel=TOL[precision], abs=0.0), (dt, ref["dt"])
    assert np.all(accel[:, dimension:] == 0.0), "acceleration along an unused axis"
    check_conservation(s, ref, accel, de, precision)


def test_artificial_viscosity_alone(rng, dimension, precision, device, launch):
    """No stress: the only force is the viscosity of approaching pairs; it heats (sum m de > 0)."""
    s = System(rng, dimension, precision, device)
    sigma = np.zeros((s.n, 3, 3))
    accel, de, dt = run_momentum_energy(s, sigma, launch)
    ref = np_momentum_energy(s, sigma)
    assert np.count_nonzero(ref["Pi"] > 0.0) >= 2
    assert_close(accel, ref["accel"], precision, "accel (viscosity)")
    assert_close(de, ref["de"], precision, "de/dt (viscosity)")
    assert dt == pytest.approx(ref["dt"], rel=TOL[precision], abs=0.0)
    check_conservation(s, ref, accel, de, precision)
    # Each pair term of de is -1/2 m_j v_ij . (-Pi_ij grad_i W_ij) >= 0: viscosity only heats.
    assert np.sum(s.mass * de) > 0.0 and np.all(ref["de"] >= -1e-12 * np.max(np.abs(ref["de"])))


def test_viscosity_switch(rng, dimension, precision, device, launch):
    """``sph.viscosity_switch``: Pi_ij times (f_i + f_j)/2 with f = |div v| / (|div v| +
    |L - div v I/3|_F + 1e-4 c/h) from each particle's velocity gradient L (random here: some
    nearly isochoric, some compressive) against NumPy; f = 1 for uniform compression, 0.55 for
    uniaxial strain, 0 for isochoric flow."""
    s = System(rng, dimension, precision, device)
    sigma = np.zeros((s.n, 3, 3))
    L = rng.normal(size=(s.n, 3, 3)) * 1e3
    L[::2] -= np.trace(L[::2], axis1=1, axis2=2)[:, None, None] / 3 * np.eye(3)  # isochoric: f ~ 1e-4 c/h / |L|
    L[1::4] = -2e3 * np.eye(3) + 1e2 * rng.normal(size=(len(L[1::4]), 3, 3))  # mostly compression: f ~ 1
    L = L.astype(s.T.np_dtype).astype(float)
    div = np.trace(L, axis1=1, axis2=2)
    rest = L - div[:, None, None] / 3 * np.eye(3)
    f = np.abs(div) / (np.abs(div) + np.sqrt(np.sum(rest * rest, axis=(1, 2))) + 1e-4 * s.c / s.h)
    assert f.min() < 0.05 and f.max() > 0.9
    accel, de, dt = run_momentum_energy(s, sigma, launch, hourglass=(0.0, L), av_switch_on=True,
                                        specialise={"switch": True})
    ref = np_momentum_energy(s, sigma, switch=f)
    assert_close(accel, ref["accel"], precision, "accel (switched viscosity)")
    assert_close(de, ref["de"], precision, "de/dt (switched viscosity)")
    check_conservation(s, ref, accel, de, precision)
    unswitched = np_momentum_energy(s, sigma)["accel"]
    assert np.max(np.abs(unswitched - ref["accel"])) > 0.1 * np.max(np.abs(unswitched))
    out = wp.zeros(3, dtype=wp.float64, device="cpu")
    cases = [-np.eye(3), np.diag([-1.0, 0.0, 0.0]), np.diag([-1.0, 0.5, 0.5])]
    wp.launch(switch_kernel(), dim=3, inputs=[wp.array(np.array(cases), dtype=wp.mat33d, device="cpu")],
              outputs=[out], device="cpu")
    np.testing.assert_allclose(out.numpy(), [1.0, 3.0 / (3.0 + np.sqrt(6.0)), 0.0], atol=1e-5)


@functools.cache
def switch_kernel():
    """f of kernels/physics/viscosity.py ``switch_factor`` for unit velocity gradients (c/h = 1e-2 1/s: a
    1e-6 floor), float64."""
    V = viscosity.build("float64")

    @wp.kernel(module="test_viscosity_switch")
    def switch(L: wp.array(dtype=wp.mat33d), f: wp.array(dtype=wp.float64)):
        i = wp.tid()
        f[i] = V.switch_factor(L[i], wp.float64(1.0), wp.float64(100.0))

    return switch


def test_artificial_viscosity_off_when_receding(rng, dimension, precision, device, launch):
    """Homologous expansion: every pair recedes, Pi = 0, so no stress means no force at all."""
    s = System(rng, dimension, precision, device, velocity="expanding")
    accel, de, dt = run_momentum_energy(s, np.zeros((s.n, 3, 3)), launch)
    assert np.all(accel == 0.0) and np.all(de == 0.0)
    # dt from the signal speed alone: mu_max = 0 and no force.
    G = np.array([MATERIALS[s.material_names[k]].shear_modulus for k in s.material_id])
    c_long = np.sqrt(s.c ** 2 + 4.0 * G / (3.0 * s.rho))
    assert dt == pytest.approx(np.min(0.3 * s.h / (1.6 * c_long)), rel=TOL[precision], abs=0.0)


def test_dt_force_criterion(rng, dimension, precision, device, launch):
    """dt_signal takes the force limit sqrt(h/|a|) where it is the smaller one: a gas (G = 0)
    with a tiny sound speed, at rest, under a large pressure."""
    s = System(rng, dimension, precision, device, velocity="rest")
    s.material_names = ["ideal_gas", "ideal_gas"]
    s.set(c=np.full(s.n, 1.0))
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    accel, de, dt = run_momentum_energy(s, sigma, launch)
    ref = np_momentum_energy(s, sigma)
    i = np.argmin(np.minimum(ref["dt_cfl"], ref["dt_force"]))
    assert ref["dt_force"][i] < ref["dt_cfl"][i]
    assert dt == pytest.approx(ref["dt"], rel=TOL[precision], abs=0.0)
    assert_close(accel, ref["accel"], precision, "accel")
    assert np.all(de == 0.0)  # at rest: no work


@pytest.mark.parametrize("exponent", [4.0, 3.5], ids=["n4", "n3.5"])
def test_artificial_stress_pair_term(rng, dimension, precision, device, neighbors, exponent, launch):
    """Artificial stress in the momentum equation (kernels/physics/momentum_energy.py docstring):
    A_ij gains (f_ij^n - c_ij) (R_i + R_j), f_ij = W(r_ij, h_ij) / W(dp_ij, h_ij), dp_ij and c_ij
    the means of the particles' spacings and lattice weights; its work enters de/dt like the
    viscosity's (-1/2 m_j v_ij . F_ij), so momentum and energy stay conserved. Some particles
    carry R = 0 (no tension). n = 4 takes the kernel's f^2 f^2 path, n = 3.5 the pow path."""
    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    d = dimension
    R = np.zeros((s.n, 3, 3))
    for i in range(s.n):
        if i % 3 == 2:
            continue  # compression: R = 0
        a = rng.normal(size=(d, d))
        R[i, :d, :d] = -(a @ a.T) * 1e3  # negative semi-definite (m^5/(kg s^2) scale of sigma/rho^2)
    R = R.astype(s.T.np_dtype).astype(np.float64)
    spacing = (DX * rng.uniform(0.9, 1.1, s.n)).astype(s.T.np_dtype).astype(np.float64)
    offset = rng.uniform(0.2, 0.6, s.n).astype(s.T.np_dtype).astype(np.float64)
    art = {"R": R, "spacing": spacing, "offset": offset, "n": exponent}
    accel, de, _ = run_momentum_energy(s, sigma, launch, neighbors=neighbors, art=art)
    ref = np_momentum_energy(s, sigma)
    pr = s.pairs("cubic_spline")
    sp = 0.5 * (spacing[:, None] + spacing[None, :])
    f = pr["w"] / np_kernel("cubic_spline", d, sp, pr["hij"])[0]
    weight = np.where(pr["others"], f ** exponent - 0.5 * (offset[:, None] + offset[None, :]), 0.0)
    Fa = np.einsum("ij,ijab,ijb->ija", weight, R[:, None] + R[None, :], pr["grad"])
    assert np.abs(Fa).max() > 0.1 * np.abs(ref["F"]).max(), "the artificial stress term is negligible"
    check_with_extra_pair_force(s, ref, Fa, accel, de, precision, "artificial stress")


def np_hourglass(s: System, L, zeta):
    """The hourglass viscosity's pair forces (kernels/physics/momentum_energy.py docstring):
    F_ij = -zeta cbar_ij h_ij / rhobar_ij (F_ij / r_ij) (v_ij - (L_i + L_j)/2 r_ij), with
    F_ij / r_ij = -grad_i W_ij . r_ij / r_ij^2 >= 0."""
    pr = s.pairs("cubic_spline")
    rij, r, hij, grad = pr["rij"], pr["r"], pr["hij"], pr["grad"]
    with np.errstate(invalid="ignore", divide="ignore"):
        f_over_r = np.where(pr["others"], -np.einsum("ija,ija->ij", grad, rij) / r ** 2, 0.0)
    cbar = 0.5 * (s.c[:, None] + s.c[None, :])
    rhobar = 0.5 * (s.rho[:, None] + s.rho[None, :])
    vij = s.v[:, None, :] - s.v[None, :, :]
    lbar = 0.5 * (L[:, None] + L[None, :])
    dv = vij - np.einsum("ijab,ijb->ija", lbar, rij)
    return -(zeta * cbar * hij / rhobar * f_over_r)[:, :, None] * dv, dv


def random_velocity_gradients(rng, s: System, scale=5000.0):
    L = np.zeros((s.n, 3, 3))
    L[:, :s.d, :s.d] = rng.normal(0.0, scale, (s.n, s.d, s.d))
    return L.astype(s.T.np_dtype).astype(np.float64)


def test_hourglass_pair_term(rng, dimension, precision, device, neighbors, launch):
    """The hourglass viscosity adds F_ij (np_hourglass) to the pair force and -1/2 m_j v_ij . F_ij
    to de/dt, so momentum and total energy stay conserved to round-off; L_i random per particle
    (the pair term only needs (L_i + L_j)/2)."""
    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    L = random_velocity_gradients(rng, s)
    zeta = 0.2
    accel, de, _ = run_momentum_energy(s, sigma, launch, neighbors=neighbors, hourglass=(zeta, L))
    ref = np_momentum_energy(s, sigma)
    Fh, _ = np_hourglass(s, L, zeta)
    assert np.abs(Fh).max() > 0.01 * np.abs(ref["F"]).max(), "the hourglass term is negligible"
    check_with_extra_pair_force(s, ref, Fh, accel, de, precision, "hourglass viscosity")


def np_xsph(s: System, eps: float):
    """eps sum_j m_j / rhobar_ij (v_j - v_i) W_ij (Monaghan 1989; kernels/physics/momentum_energy.py), and
    the sum of the terms' magnitudes (the round-off scale)."""
    pr = s.pairs("cubic_spline")
    w = np.where(pr["others"], pr["w"], 0.0)
    rhobar = 0.5 * (s.rho[:, None] + s.rho[None, :])
    vji = s.v[None, :, :] - s.v[:, None, :]
    terms = eps * (s.mass[None, :] * w / rhobar)[:, :, None] * vji
    return terms.sum(axis=1), np.abs(terms).sum(axis=1).max()


def test_xsph_velocity(rng, dimension, precision, device, neighbors, launch):
    """The XSPH velocity (``sph.xsph``): the momentum kernels write eps sum_j m_j/rhobar_ij (v_j - v_i)
    W_ij, against NumPy all pairs to the pair tests' tolerance of the terms' magnitude; it moves
    no momentum (sum_i m_i dv_i = 0: each pair's two terms cancel, 1e-5 / 1e-12 of the magnitude,
    as check_conservation), vanishes for a uniform velocity (exactly), and leaves the forces alone."""
    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    extra = {}
    accel, de, _ = run_momentum_energy(s, sigma, launch, neighbors=neighbors, xsph=0.5, extra=extra)
    got = extra["xsph_velocity"]
    want, scale = np_xsph(s, 0.5)
    assert np.abs(want).max() > 0.05 * scale  # not a cancelling sum
    assert_close(got, want, precision, "XSPH velocity", scale=scale)
    tol = {"float64": 1e-12, "float32": 1e-5}[precision]
    assert np.abs(s.mass @ got).max() <= tol * scale * s.mass.sum()
    a0, de0, _ = run_momentum_energy(s, sigma, launch, neighbors=neighbors)  # (a "skin" list: another order)
    assert_close(accel, a0, precision, "accel with and without XSPH")
    assert_close(de, de0, precision, "de/dt with and without XSPH")
    s.set(v=np.tile([3.0, -2.0, 1.0], (s.n, 1)))
    run_momentum_energy(s, sigma, launch, neighbors=neighbors, xsph=0.5, extra=extra)
    assert not extra["xsph_velocity"].any()


#: The builds compared with the general one; ``static``: the SPH kernel (the System's cubic spline)
#: and the dimension fixed at compile time too (kernels/physics/sph_kernel.py), as the stepper does on CUDA.
SPECIALISED = [dict(art=False, hourglass=False, images=False, xsph=False),
               dict(art=True, hourglass=False, images=False, xsph=False, static=True),
               dict(art=False, hourglass=True, images=True, xsph=False, static=True),
               dict(art=True, hourglass=False, images=False, xsph=False, lanes=4, static=True),
               dict(art=True, hourglass=False, images=True, xsph=True, lanes=4, static=True),
               dict(art=True, hourglass=True, images=True, xsph=True, lanes=8),
               # half the particles share h: in float64 their pairs take the artificial stress's 1/W(s)
               # from the row, the others compute it (float32 computes it for every pair)
               dict(art=True, hourglass=False, images=False, xsph=False, static=True, mixed_h=True)]


@pytest.mark.parametrize("spec", SPECIALISED, ids=["plain", "art-static", "hourglass-images-static",
                                                   "art-lanes4-static", "art-images-xsph-lanes4-static",
                                                   "general-lanes8", "art-mixed-h"])
def test_specialised_pair_kernels_equal_the_general_build(rng, dimension, precision, device, neighbors, spec, launch):
    """The stepper's CUDA builds (kernels/physics/momentum_energy.py ``pair_kernels`` and
    kernels/physics/velocity_gradient.py ``gradient_kernels`` without the code of absent terms, and with
    several threads per list row: kernels/device/lanes.py) give what the general build gives, on a
    system with exactly the terms the build keeps switched on (artificial stress, hourglass viscosity,
    a mirror plane, XSPH), corrected gradients and each neighbour search. Same arithmetic, in the
    same order without lanes, in partial sums with them: equal to the pair tests' tolerance
    (assert_close, a few ulps of the largest pair term). Lanes need CUDA (register shuffles)."""
    if spec.get("lanes", 1) > 1 and not wp.get_device(device).is_cuda:
        pytest.skip("several lanes per row need CUDA (kernels/device/lanes.py)")
    spec = dict(spec)
    static = {}
    if spec.pop("static", False):  # the System's kernel (run_momentum_energy's default) and dimension
        static = dict(kernel_type=KERNEL_TYPES["cubic_spline"], dimension=dimension)
        spec.update(static)
    s = System(rng, dimension, precision, device)
    if spec.pop("mixed_h", False):  # half the particles share h (see SPECIALISED)
        s.set(h=np.where(np.arange(s.n) % 2 == 0, 1.3 * DX, s.h))
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    correction = np.tile(np.eye(3), (s.n, 1, 1)) + 0.1 * rng.normal(size=(s.n, 3, 3))
    kw = dict(neighbors=neighbors, correction=correction)
    if spec["art"]:
        R = np.zeros((s.n, 3, 3))
        a = rng.normal(size=(s.n, dimension, dimension))
        R[:, :dimension, :dimension] = -np.einsum("iab,icb->iac", a, a) * 1e3
        kw["art"] = {"R": R, "spacing": np.full(s.n, DX), "offset": np.full(s.n, 0.3), "n": 4.0}
    if spec["hourglass"]:
        kw["hourglass"] = (0.2, random_velocity_gradients(rng, s))
    if spec["images"]:
        kw["planes"] = plane_and_images(rng, s)[0]
    if spec["xsph"]:
        kw["xsph"] = 0.5
    out_general, out_special = {}, {}
    general = run_momentum_energy(s, sigma, launch, extra=out_general, **kw)
    special = run_momentum_energy(s, sigma, launch, specialise=spec, extra=out_special, **kw)
    for what, a, b in zip(("accel", "de/dt"), special[:2], general[:2]):
        assert_close(a, b, precision, what)
    if spec["xsph"]:
        assert_close(out_special["xsph_velocity"], out_general["xsph_velocity"], precision, "XSPH velocity")
    assert special[2] == pytest.approx(general[2], rel=TOL[precision], abs=0.0)
    grad = dict(neighbors=neighbors, corrected=1, planes=kw.get("planes"))
    grad_spec = {"images": spec["images"], "lanes": spec.get("lanes", 1), **static}
    for what, a, b in zip(("grad v", "drho/dt"), run_velocity_gradient(s, launch, specialise=grad_spec, **grad),
                          run_velocity_gradient(s, launch, **grad)):
        assert_close(a, b, precision, what)


@pytest.mark.parametrize("neighbors", ["list", "short", "skin"])
def test_prefetch_walks_the_same_neighbours(rng, dimension, precision, device, neighbors, launch):
    """Both list loops read their next list entry an iteration ahead with ``prefetch``
    (kernels/neighbors/neighbor_list.py ``entry_walk``, the CUDA default): the same neighbours in the same
    order, so the same bits as without, at every row length, including the rows of 0 and 1 entries
    that the walk's edges handle (three particles moved apart: one alone, two a pair; with 4 lanes
    on CUDA, lanes of 0 and 1 entries besides)."""
    s = System(rng, dimension, precision, device)
    x = s.x.copy()
    x[0, 0] += 40.0 * DX  # no neighbour
    x[1, 0] += 80.0 * DX  # a pair: one neighbour each
    x[2] = x[1] + np.array([0.6, 0.0, 0.0]) * DX
    s.set(x=x)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    R = np.zeros((s.n, 3, 3))
    a = rng.normal(size=(s.n, dimension, dimension))
    R[:, :dimension, :dimension] = -np.einsum("iab,icb->iac", a, a) * 1e3
    kw = dict(neighbors=neighbors, correction=np.tile(np.eye(3), (s.n, 1, 1)) + 0.1 * rng.normal(size=(s.n, 3, 3)),
              art={"R": R, "spacing": np.full(s.n, DX), "offset": np.full(s.n, 0.3), "n": 4.0})
    lanes = 4 if wp.get_device(device).is_cuda else 1
    base = dict(art=True, hourglass=False, images=False, xsph=False, lanes=lanes,
                kernel_type=KERNEL_TYPES["cubic_spline"], dimension=dimension)
    results = {}
    for prefetch in (False, True):
        spec = dict(base, prefetch=prefetch)
        s._rng = np.random.default_rng(7)  # the "skin" list's earlier positions: the same both times
        grad = run_velocity_gradient(s, launch, neighbors=neighbors, corrected=1,
                                     specialise={k: spec[k] for k in ("images", "lanes", "kernel_type", "dimension",
                                                                      "prefetch")})
        s._rng = np.random.default_rng(7)
        results[prefetch] = run_momentum_energy(s, sigma, launch, specialise=spec, **kw)[:3] + grad
    got = np.abs(results[False][0]).max(axis=1)
    assert got[0] == 0.0 and got[1] > 0.0 and got[2] > 0.0  # the lone particle feels nothing, the pair does
    for what, a0, a1 in zip(("accel", "de/dt", "mu max", "grad v", "drho/dt"), results[False], results[True]):
        assert np.array_equal(np.asarray(a0), np.asarray(a1)), what


def test_hourglass_spares_linear_fields_and_damps_checkerboards(rng, dimension, precision, device, launch):
    """No stress, no viscosity: (1) a linear velocity field v = L0 x with L_i = L0 (any mix of
    rotation and strain rate) gets no hourglass force at any particle, edges included (exact in
    the pair term; round-off bound 1e-5 f32 / 1e-12 f64 of the force the same zeta exerts on (2));
    (2) a checkerboard v = (-1)^(i) A added to it is pushed back: the power sum_i m_i v_i . a_i
    is negative and is all turned into heat (sum m de/dt = -that)."""
    s = System(rng, dimension, precision, device, velocity="rest")
    d = dimension
    L0 = np.zeros((3, 3))
    L0[:d, :d] = rng.normal(0.0, 5000.0, (d, d))
    L0 = L0.astype(s.T.np_dtype).astype(np.float64)
    L = np.tile(L0, (s.n, 1, 1))
    s.set(v=s.x @ L0.T)
    zero = np.zeros((s.n, 3, 3))
    av_off = dict(av_alpha=0.0, av_beta=0.0)
    lin, _, _ = run_momentum_energy(s, zero, launch, hourglass=(0.2, L), **av_off)
    parity = np.zeros((s.n, 3))
    idx = np.indices(System.SHAPES[d]).reshape(d, -1).sum(axis=0)
    parity[:, :d] = np.where(idx % 2 == 0, 1.0, -1.0)[:, None] * 5.0
    linear_v = s.v.copy()
    s.set(v=linear_v + parity)
    checker, de, _ = run_momentum_energy(s, zero, launch, hourglass=(0.2, L), **av_off)
    scale = np.abs(checker).max()
    assert scale > 0.0
    # rounding of v_ij - L0 r_ij in the kernel: a few ulps of |v| ~ 5000 |x| per pair
    tol = {"float64": 1e-12, "float32": 1e-5}[precision]
    assert np.abs(lin).max() <= tol * scale * (np.abs(linear_v).max() / 5.0), np.abs(lin).max() / scale
    power = np.sum(s.mass[:, None] * parity * checker)
    assert power < 0.0
    total = np.sum(s.mass * (np.einsum("ia,ia->i", s.v, checker) + de))
    assert abs(total) <= 1e-4 * abs(power) if precision == "float32" else abs(total) <= 1e-10 * abs(power)
    assert np.sum(s.mass * de) > 0.0


def plane_and_images(rng, s: System):
    """A symmetry plane n.x = x_min - 0.3 dx (n = e_x) for System ``s``, as a one-plane Warp array,
    with its reflection P and a System of 2n particles: s's followed by their explicit images
    (x' = P x, v' = P v, h, m, rho, c copied). Checks that some images fall within the support."""
    from sphwarp.kernels.physics import boundary as boundary_kernels

    normal = np.zeros(3)
    normal[0] = 1.0
    offset = float(s.x[:, 0].min() - 0.3 * DX)
    Pm = np.eye(3) - 2.0 * np.outer(normal, normal)
    Bd = boundary_kernels.build(s.precision)
    plane = Bd.Plane()
    plane.normal, plane.offset, plane.friction = s.T.vec3(*normal), offset, 0.0
    x_img = s.x - 2.0 * (s.x @ normal - offset)[:, None] * normal
    assert np.linalg.norm(s.x[:, None] - x_img[None], axis=2).min() < 2.0 * s.h.min()  # images in range
    s2 = System(rng, s.d, s.precision, s.device)
    s2.n, s2.material_id, s2.h_max = 2 * s.n, np.concatenate([s.material_id, s.material_id]), s.h_max
    s2.set(x=np.concatenate([s.x, x_img]), v=np.concatenate([s.v, s.v @ Pm]),
           **{k: np.concatenate([getattr(s, k)] * 2) for k in ("h", "mass", "rho", "c")})
    return wp.array([plane], dtype=Bd.Plane, device=s.device), Pm, s2


def test_mirror_plane_equals_explicit_images(rng, dimension, precision, device, launch):
    """A symmetry plane (kernels/physics/boundary.py) acts like the mirrored particles themselves: the
    momentum-energy kernel with a plane n.x = x_min - 0.3 dx gives, on every particle, what it
    gives without the plane on the system doubled by explicit images (x' = P x, v' = P v,
    sigma' = P sigma P, R' = P R P, L' = P L P, scalars copied), with viscosity, artificial stress,
    the hourglass viscosity and XSPH on. Same tolerance as the pair tests (the sums differ in order)."""
    s = System(rng, dimension, precision, device)
    d, T = dimension, s.T
    sigma = s.stress().astype(T.np_dtype).astype(np.float64)
    R = np.zeros((s.n, 3, 3))
    for i in range(s.n):
        a = rng.normal(size=(d, d))
        R[i, :d, :d] = -(a @ a.T) * 1e3
    R = R.astype(T.np_dtype).astype(np.float64)
    L = random_velocity_gradients(rng, s)
    planes, Pm, s2 = plane_and_images(rng, s)
    spacing, art_offset = np.full(s.n, DX), np.full(s.n, 0.4)
    art = {"R": R, "spacing": spacing, "offset": art_offset, "n": 4.0}
    x_plane, x_both = {}, {}
    a_plane, de_plane, _ = run_momentum_energy(s, sigma, launch, art=art, hourglass=(0.2, L), planes=planes,
                                               xsph=0.5, extra=x_plane)
    n = s.n
    mirror = lambda t: Pm @ t @ Pm  # noqa: E731
    art2 = {"R": np.concatenate([R, mirror(R)]), "spacing": np.concatenate([spacing] * 2),
            "offset": np.concatenate([art_offset] * 2), "n": 4.0}
    a_both, de_both, _ = run_momentum_energy(s2, np.concatenate([sigma, mirror(sigma)]), launch, art=art2,
                                             hourglass=(0.2, np.concatenate([L, mirror(L)])), xsph=0.5, extra=x_both)
    assert_close(a_plane, a_both[:n], precision, "accel with a plane vs explicit images")
    assert_close(de_plane, de_both[:n], precision, "de/dt with a plane vs explicit images")
    assert_close(x_plane["xsph_velocity"], x_both["xsph_velocity"][:n], precision, "XSPH velocity")
    # the plane matters: without it the accelerations differ
    a_free, _, _ = run_momentum_energy(s, sigma, launch, art=art, hourglass=(0.2, L))
    assert np.abs(a_free - a_plane).max() > 0.01 * np.abs(a_both[:n]).max()


def test_wall_friction_bound_against_numpy(rng, dimension, precision, device, launch):
    """The image kernel's wall-friction bound (kernels/physics/boundary.py ``friction_push``, applied
    after the rates by ``apply_wall_friction``, tests/test_wall_friction.py): mu max(a_n, 0) n per
    particle, a_n = (a with the plane - a without) . n the images' push, for a plane of friction 0.4;
    the friction itself no longer enters a. Tolerance: the images' acceleration to the pair tests'
    round-off (it is a difference of two sums), 1e-9 (float64) / 1e-4 (float32) of max |a|."""
    from sphwarp.kernels.physics import boundary as boundary_kernels

    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    planes, _, _ = plane_and_images(rng, s)
    plane = planes.numpy()[0]
    Bd = boundary_kernels.build(precision)
    rough = Bd.Plane()
    rough.normal, rough.offset, rough.friction = s.T.vec3(*plane["normal"]), float(plane["offset"]), 0.4
    n = np.zeros(3)
    n[0] = 1.0
    tol = {"float64": 1e-9, "float32": 1e-4}[precision]
    pushed = []
    for sign in (1.0, -1.0):  # compression: the images push; tension: they pull, no friction
        extra = {}
        a_plane, _, _ = run_momentum_energy(s, sign * sigma, launch, extra=extra,
                                            planes=wp.array([rough], dtype=Bd.Plane, device=device))
        a_free, _, _ = run_momentum_energy(s, sign * sigma, launch)
        a_n = (a_plane - a_free) @ n
        expected = 0.4 * np.maximum(a_n, 0.0)[:, None] * n
        np.testing.assert_allclose(extra["friction_push"], expected, atol=tol * np.abs(a_plane).max(), rtol=0)
        pushed.append(a_n > 0.0)
    assert pushed[0].any() and (~pushed[1]).any()
    a_smooth, _, _ = run_momentum_energy(s, -sigma, launch, planes=planes)
    np.testing.assert_array_equal(a_plane, a_smooth)  # the bound is all the image kernel adds


@pytest.mark.parametrize("lattice", ["cubic", "hexagonal"])
def test_consistent_artificial_stress_on_a_lattice(rng, dimension, precision, device, lattice, launch):
    """The lattice weight c (sphwarp.setup.build.artificial_stress_offset) on an ideal lattice, h = 1.3 dx,
    with R linear in x and no stress or viscosity: away from the edges (> 2h), Monaghan's form
    (c = 0) pushes exactly like a stress c rho^2 R through the plain SPH divergence, and the
    consistent form (f^n - c) exerts no force. Both hold to round-off, by the lattice's symmetry
    (every second moment sum_j w(r) r_ij (x) r_ij is isotropic on the square, cubic and 2D hexagonal
    lattices; the 3D hexagonal stacking is isotropic only to about 1e-3, measured 1.09e-3)."""
    from sphwarp.setup import geometry
    from sphwarp.setup.build import artificial_stress_offset

    if dimension == 1 and lattice == "hexagonal":
        pytest.skip("1D has one lattice")
    d = dimension
    half = {1: 8.0, 2: 5.0, 3: 3.6}[d] * DX
    x = geometry.lattice_points([-half] * 3, [half] * 3, DX, d, lattice)
    s = System(rng, d, precision, device, velocity="rest")
    n = len(x)
    vol = geometry.particle_volume(DX, d, lattice)
    rho0 = MATERIALS["basalt"].rho0
    s.n, s.material_id = n, np.zeros(n, dtype=np.int32)
    s.set(x=x, v=np.zeros((n, 3)), h=np.full(n, 1.3 * DX), mass=np.full(n, rho0 * vol), rho=np.full(n, rho0),
          c=np.full(n, 3000.0))
    s.h_max = float(s.h.max())
    g = rng.normal(size=(3, 3)) * 1e5
    R = np.zeros((n, 3, 3))
    R[:, :d, :d] = -np.eye(d) * 1e3 + (s.x @ g)[:, :d, None] * np.ones((d, d)) * 0.3
    R = 0.5 * (R + R.transpose(0, 2, 1))
    R = R.astype(s.T.np_dtype).astype(np.float64)
    c = artificial_stress_offset(d, "cubic_spline", 1.3, 4.0, lattice, precision, device)
    assert 0.05 < c < 1.0
    inner = np.all(np.abs(s.x[:, :d]) < half - 2.0 * 1.3 * DX - 0.5 * DX, axis=1)
    assert inner.sum() >= 1
    zero = np.zeros((n, 3, 3))

    def art_accel(offset):
        art = {"R": R, "spacing": np.full(n, DX), "offset": np.full(n, offset), "n": 4.0}
        return run_momentum_energy(s, zero, launch, art=art)[0][inner]

    plain, _, _ = run_momentum_energy(s, R * rho0 ** 2, launch)  # stress_term = sigma / rho^2 = R
    monaghan, consistent = art_accel(0.0), art_accel(c)
    scale = np.abs(monaghan).max()
    assert scale > 0.0
    # float32: f^n - c cancels to ~1e-7 per pair, summed over up to 100 neighbours (measured <= 2e-5)
    tol = 2e-3 if (d == 3 and lattice == "hexagonal") else {"float64": 1e-10, "float32": 1e-4}[precision]
    err = np.abs(monaghan - c * plain[inner]).max()
    assert err <= tol * scale, f"Monaghan's form vs c x plain stress: {err / scale:.2e}"
    assert np.abs(consistent).max() <= tol * scale, np.abs(consistent).max() / scale


def test_corrected_momentum_energy(rng, dimension, precision, device, neighbors, launch):
    """With the kernel-gradient correction (kernels/physics/momentum_energy.py docstring):
    a_i = sum_j m_j [(s_i B_i + s_j B_j) - Pi_ij] grad_i W_ij, s = sigma/rho^2,
    de_i = -sum_j m_j v_ij . (s_i B_i grad_i W_ij) + 1/2 sum_j m_j Pi_ij v_ij . grad_i W_ij;
    momentum and total energy still conserved to round-off."""
    s = System(rng, dimension, precision, device)
    sigma = s.stress().astype(s.T.np_dtype).astype(np.float64)
    Bm = np.tile(np.eye(3), (s.n, 1, 1))
    d = dimension
    Bm[:, :d, :d] += 0.2 * rng.uniform(-1, 1, size=(s.n, d, d))
    Bm = Bm.astype(s.T.np_dtype).astype(np.float64)
    accel, de, _ = run_momentum_energy(s, sigma, launch, neighbors=neighbors, correction=Bm)
    ref = np_momentum_energy(s, np.zeros_like(sigma))  # viscosity part only (and the pairs)
    pr = s.pairs("cubic_spline")
    grad = pr["grad"]
    s_rho2 = sigma / s.rho[:, None, None] ** 2
    Fi = np.einsum("iab,ibc,ijc->ija", s_rho2, Bm, grad)  # s_i B_i grad
    Fj = np.einsum("jab,jbc,ijc->ija", s_rho2, Bm, grad)  # s_j B_j grad_i W_ij
    vij = s.v[:, None, :] - s.v[None, :, :]
    want_a = ref["accel"] + np.einsum("j,ija->ia", s.mass, Fi + Fj)
    want_de = ref["de"] - np.einsum("j,ija,ija->i", s.mass, vij, Fi)
    assert_close(accel, want_a, precision, "corrected accel")
    assert_close(de, want_de, precision, "corrected de/dt")
    tol = {"float64": 1e-12, "float32": 1e-5}[precision]
    mag = np.einsum("i,j,ij->", s.mass, s.mass, np.linalg.norm(Fi + Fj, axis=2) + np.linalg.norm(ref["F"], axis=2))
    assert np.max(np.abs(np.einsum("i,ia->a", s.mass, accel))) <= tol * mag
    vmax = np.max(np.linalg.norm(s.v, axis=1))
    assert abs(np.sum(s.mass * (np.einsum("ia,ia->i", s.v, accel) + de))) <= tol * 2 * vmax * mag


# -- crack front (kernels/physics/damage.py build_front) -------------------------------------------------
def np_crack_front(s: System, offsets, flags, materials, spacing, rate, active):
    """The front's rule from the module docstring of kernels/physics/damage.py, all pairs: a
    brittle particle i (flaws, D < 1, its material's front on, its own rate below one crack's
    c_g / h) in tension (sigma_1 > 0), with sigma_1 sqrt(2 pi dx / TIP_RATIO^2) >= K_IC, next to a
    fully damaged brittle j within FRONT_REACH dx with r . sigma_i r <= sigma_1 |r|^2 / 2, gets the
    rate c_g / h_i and at least one active flaw. Returns (rate, active, the smallest
    DAMAGE_STEP / rate set)."""
    from sphwarp.kernels.physics import damage as dk
    rate, active, dt = rate.copy(), active.copy(), np.inf
    flawed = offsets[1:] > offsets[:-1]
    sigma = s.S - s.p[:, None, None] * np.eye(3)
    for i in range(s.n):
        mat = materials[s.material_id[i]]
        g1 = mat["crack_speed"] / s.h[i]
        if not flawed[i] or s.damage[i] >= 1.0 or not flags[s.material_id[i]] or rate[i] >= g1:
            continue
        s1 = np.linalg.eigvalsh(sigma[i]).max()
        if s1 <= 0.0 or s1 * math.sqrt(2.0 * math.pi * spacing[i]) / dk.TIP_RATIO < mat["fracture_toughness"]:
            continue
        r = s.x - s.x[i]
        d2 = np.einsum("ja,ja->j", r, r)
        plane = np.einsum("ja,ab,jb->j", r, sigma[i], r) <= 0.5 * s1 * d2
        if np.any((s.damage >= 1.0) & flawed & (d2 < (dk.FRONT_REACH * spacing[i]) ** 2) & plane
                  & (np.arange(s.n) != i)):
            rate[i], active[i], dt = g1, max(active[i], 1.0), min(dt, dk.DAMAGE_STEP / g1)
    return rate, active, dt


def front_case(rng, dimension, precision, device, gated):
    """A random handful for ``test_crack_front``: (System, flaw offsets, material rows, Warp materials,
    initial rates, initial counts, the reference's (rate, count, dt signal)); None where the front would move nowhere (or, ``gated``, where the
    gate would turn none away), so that the test sees something."""
    import dataclasses
    from sphwarp.kernels.physics import damage as dk
    from sphwarp.setup.materials import library_material
    T = real_types(precision)
    s = System(rng, dimension, precision, device)
    n = s.n
    S = random_deviatoric(rng, n, dimension, 1e8)
    S[:, 0, 0] -= 1.5e8  # (less tension along x: in 1D every r_ij lies along x, and the crack plane is across it)
    s.set(p=rng.uniform(-3e8, 0.5e8, n), S=S, damage=np.where(rng.random(n) < 0.45, 1.0, rng.uniform(0.0, 0.9, n)))
    # K_IC: the median tensile particle's sigma_1 sqrt(2 pi dx) / TIP_RATIO (0: any tension)
    s1 = np.linalg.eigvalsh(s.S - s.p[:, None, None] * np.eye(3)).max(axis=1)
    toughness = float(np.median(s1[s1 > 0]) * math.sqrt(2 * math.pi * DX) / dk.TIP_RATIO) if gated else 0.0
    mats = [dataclasses.replace(library_material("basalt"), flaw_model="probabilistic", fracture_toughness=toughness),
            dataclasses.replace(library_material("basalt"), flaw_model="probabilistic")]
    params = [material_params(m, precision) for m in mats]
    fields = [{"crack_speed": float(p.crack_speed), "fracture_toughness": float(p.fracture_toughness)} for p in params]
    offsets = np.concatenate([[0], np.cumsum(np.where(rng.random(n) < 0.1, 0, 2))]).astype(np.int32)
    g1 = np.array([fields[k]["crack_speed"] for k in s.material_id]) / s.h
    rate0 = np.where(rng.random(n) < 0.15, 2.0 * g1, np.where(rng.random(n) < 0.5, 0.0, 0.5 * g1))
    rate0 = rate0.astype(T.np_dtype).astype(np.float64)
    active0 = np.where(rng.random(n) < 0.5, 0.0, 3.0)
    flags, spacing = np.array([1, 1], dtype=np.int32), np.full(n, DX)
    want = np_crack_front(s, offsets, flags, fields, spacing, rate0, active0)
    rate = want[0]
    ungated = np_crack_front(s, offsets, flags, [dict(f, fracture_toughness=0.0) for f in fields], spacing, rate0,
                             active0)[0]
    if not np.any(rate != rate0) or (gated and not np.any(ungated != rate)):
        return None
    return s, offsets, wp.array(params, dtype=T.MaterialParams, device=device), rate0, active0, want


@pytest.mark.parametrize("gated", [False, True], ids=["any-tension", "toughness"])
def test_crack_front(rng, dimension, precision, device, neighbors, launch, gated):
    """The crack-front kernel against its rule (``np_crack_front``) on a handful of particles in
    tension and compression, some fully damaged, some without flaws, the two materials' fronts on
    (basalt's gated by a toughness that lets about half of the tensile particles through when
    ``gated``), over the grid, the list, a short list and a Verlet list; the first random handful
    where the front moves somewhere (and, gated, the gate turns someone away). Which rates and counts
    are set must match the reference's float64 decisions on the kernel's inputs exactly (none lies
    within round-off of a threshold here), the rates to round-off."""
    from sphwarp.kernels.physics import damage as dk
    T = real_types(precision)
    for _ in range(100):
        case = front_case(rng, dimension, precision, device, gated)
        if case is not None:
            break
    assert case is not None, "no random handful in 100 has the front moving"
    s, offsets, materials, rate0, active0, (want_rate, want_active, want_dt) = case
    n, flags, spacing = s.n, np.array([1, 1], dtype=np.int32), np.full(s.n, DX)
    g, x, nb = s.grid(neighbors)
    rate = wp.array(rate0.astype(T.np_dtype), dtype=T.Real, device=device)
    active = wp.array(active0.astype(T.np_dtype), dtype=T.Real, device=device)
    dt = wp.array([1e30], dtype=T.Real, device=device)
    kernel = dk.build_front(precision).crack_front
    launch(kernel, n, device, **nb, lanes=g.lanes, h_max=s.h_max_array(), x=x, h=s.arr("h"),
           spacing=wp.array(spacing.astype(T.np_dtype), dtype=T.Real, device=device), pressure=s.arr("p"),
           deviatoric_stress=s.arr("S"), damage=s.arr("damage"),
           flaw_offsets=wp.array(offsets, dtype=wp.int32, device=device),
           material_id=wp.array(s.material_id, dtype=wp.int32, device=device), materials=materials,
           front_on=wp.array(flags, dtype=wp.int32, device=device), radius=dk.FRONT_REACH * DX, n_rows=n,
           active_flaws=active, damage_rate=rate, dt_signal=dt)
    np.testing.assert_array_equal(rate.numpy() != rate0.astype(T.np_dtype), want_rate != rate0)
    assert_close(rate.numpy(), want_rate, precision, "damage rate")
    np.testing.assert_array_equal(active.numpy(), want_active.astype(T.np_dtype))
    assert_close(dt.numpy()[0], want_dt, precision, "dt signal", scale=want_dt)


# -- the nonlocal damage pass (kernels/physics/damage.py build_nonlocal) --------------------------------
def np_nonlocal_damage(s: System, offsets, thresholds, fields, strain, rate, active):
    """The nonlocal pass's rule (build_nonlocal's docstring), all pairs: for a brittle particle i in
    local tension, not fully damaged, of a material with R > 0, the averages over the brittle,
    intact particles j of its material within R (i included), weights (1 - r^2/R^2)^2 m_j / rho_j:
    the strain eps_i, then the count n_i = mean of the probabilistic counts n_j(eps_i); the rate
    n^(1/3) c_g / h (n < 1) or (1 + gamma (n - 1))^(1/3) c_g / h, and the active count max(n_act, n).
    Returns (rate, active, the smallest DAMAGE_STEP / rate set)."""
    from sphwarp.kernels.physics import damage as dk
    rate, active, dt = rate.copy(), active.copy(), np.inf
    flawed = offsets[1:] > offsets[:-1]
    for i in range(s.n):
        f = fields[s.material_id[i]]
        R = f["nonlocal_radius"]
        if not flawed[i] or strain[i] <= 0.0 or s.damage[i] >= 1.0 or R <= 0.0:
            continue
        d2 = np.einsum("ja,ja->j", s.x - s.x[i], s.x - s.x[i])
        member = flawed & (s.material_id == s.material_id[i]) & (s.damage < 1.0) & (d2 < R * R)
        w = np.where(member, (1.0 - d2 / (R * R)) ** 2 * s.mass / s.rho, 0.0)
        eps = (w * strain).sum() / w.sum()
        counts = np.zeros(s.n)
        for j in np.flatnonzero(member):
            e_min, x = thresholds[offsets[j]], thresholds[offsets[j] + 1]
            if eps >= e_min:
                counts[j] = 1.0 + min(x * ((eps / e_min) ** f["weibull_m"] - 1.0), dk.COUNT_MAX)
        n = (w * counts).sum() / w.sum()
        active[i] = max(active[i], n)
        if n <= 0.0:
            continue
        g = (n ** (1 / 3) if n < 1.0 else (1.0 + f["flaw_growth"] * (n - 1.0)) ** (1 / 3)) * f["crack_speed"] / s.h[i]
        rate[i], dt = g, min(dt, dk.DAMAGE_STEP / g)
    return rate, active, dt


@pytest.mark.parametrize("cells", ["fresh", "stale"])
def test_nonlocal_damage(rng, dimension, precision, device, launch, cells):
    """The nonlocal damage kernel against its rule (``np_nonlocal_damage``) on a handful of particles:
    two probabilistic materials, the first nonlocal (R = 1.7 spacings), the second local (skipped),
    some particles in compression (no local tension), some fully damaged, some without flaws; over
    cells (a tenth of a spacing wide) built at the particles' positions ("fresh") or 0.6 spacings
    away along x and queried with that margin ("stale", as a Verlet list's steps between rebuilds). The counts' decisions (eps_i
    against each neighbour's weakest flaw) match the float64 reference's exactly on the kernel's
    inputs, the rates, counts and the dt signal to round-off (1e-10 in float64, 1e-4 in float32),
    and the first random handful where some particle grows and some other does not is taken."""
    import dataclasses
    from sphwarp.kernels.physics import damage as dk
    from sphwarp.setup.materials import library_material
    T = real_types(precision)
    mats = [dataclasses.replace(library_material("basalt"), flaw_model="probabilistic", crack_front=0.0,
                                nonlocal_radius=1.7 * DX),
            dataclasses.replace(library_material("basalt"), flaw_model="probabilistic", crack_front=0.0)]
    params = [material_params(m, precision) for m in mats]
    fields = [{k: float(getattr(p, k)) for k in ("nonlocal_radius", "weibull_m", "flaw_growth", "crack_speed")}
              for p in params]
    for _ in range(100):
        s = System(rng, dimension, precision, device)
        n = s.n
        offsets = np.concatenate([[0], np.cumsum(np.where(rng.random(n) < 0.15, 0, 2))]).astype(np.int32)
        pairs = np.column_stack([rng.uniform(0.6e-3, 1.4e-3, n), rng.standard_exponential(n)])
        thresholds = pairs[offsets[1:] > offsets[:-1]].ravel().astype(T.np_dtype).astype(np.float64)
        strain = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.5e-3, 1.5e-3, n)).astype(T.np_dtype)
        strain = strain.astype(np.float64)
        rate0 = np.where(rng.random(n) < 0.5, 0.0, 1e5).astype(T.np_dtype).astype(np.float64)
        active0 = np.where(rng.random(n) < 0.5, 0.0, 0.5)
        want = np_nonlocal_damage(s, offsets, thresholds, fields, strain, rate0, active0)
        grows = want[0] != rate0
        if grows.any() and (~grows & (s.material_id == 0)).any():
            break
    else:
        pytest.fail("no random handful in 100 has the nonlocal pass growing some particle and not another")
    want_rate, want_active, want_dt = want
    x = s.arr("x")
    margin = 0.0
    if cells == "stale":
        margin = 0.6 * DX
        shift = np.zeros((n, 3))
        shift[:, 0] = margin  # (all the same way: the pairs on i's +x side within R lie up to R + margin off)
        built_at = wp.array((s.x + shift).astype(T.np_dtype), dtype=T.vec3, device=device)
    else:
        built_at = x
    # (cells of a tenth of a spacing: the query's runs then reach little past the radius, so a margin too
    # small misses the particles that moved across it)
    g = NeighborGrid(dimension, 0.1 * DX, 64, n, precision, device, list_capacity=0)
    g.build(built_at)
    rate = wp.array(rate0.astype(T.np_dtype), dtype=T.Real, device=device)
    active = wp.array(active0.astype(T.np_dtype), dtype=T.Real, device=device)
    dt = wp.array([1e30], dtype=T.Real, device=device)
    kernel = dk.build_nonlocal(precision).nonlocal_damage
    launch(kernel, n, device, grid=g.cells, x=x, h=s.arr("h"), mass=s.arr("mass"), density=s.arr("rho"),
           tensile_strain=wp.array(strain.astype(T.np_dtype), dtype=T.Real, device=device), damage=s.arr("damage"),
           flaw_offsets=wp.array(offsets, dtype=wp.int32, device=device),
           thresholds=wp.array(thresholds.astype(T.np_dtype), dtype=T.Real, device=device),
           material_id=wp.array(s.material_id, dtype=wp.int32, device=device),
           materials=wp.array(params, dtype=T.MaterialParams, device=device), margin=T.Real(margin), n_rows=n,
           active_flaws=active, damage_rate=rate, dt_signal=dt)
    np.testing.assert_array_equal(rate.numpy() != rate0.astype(T.np_dtype), grows)
    assert_close(rate.numpy(), want_rate, precision, "damage rate")
    assert_close(active.numpy(), want_active, precision, "active count")
    assert_close(dt.numpy()[0], want_dt, precision, "dt signal", scale=want_dt)
