"""Weibull flaw seeding after Benz & Asphaug (1995), Comput. Phys. Commun. 87, 253, sec. 3.3.

Flaws j = 1, 2, ... of a brittle body of volume V get activation strains
    eps_j = (j / (k V))^(1/m)             (Weibull: n(eps) = k eps^m flaws per unit volume)
and are given, one by one, to particles drawn at random, until every particle has at least
one. That takes N_c ~ N ln N flaws for N particles (the coupon collector's N H_N on average),
Benz & Asphaug's minimum. The material key ``flaw_factor`` F (default 1) deals on, with the
same rule, to N_f = round(F N_c) flaws: the flaw list is a sampling of the continuous Weibull
law, and F is its convergence parameter (the continuum Grady-Kipp law is the limit of many
flaws per particle; tests/rod_model.py measures the convergence). F = 1 gives exactly the
flaws of Benz & Asphaug's rule. Each particle keeps *all* its flaws: the thresholds are
stored in compressed-row form (``offsets`` of length N + 1 and ``thresholds`` of length N_f,
ascending within each particle), so nothing is truncated; memory is 4 (or 8, float64) bytes
per flaw, about 4 F ln N bytes per particle (56 F MB for 10^6 particles in float32).

Units: ``weibull_k`` is per m^3 in every dimension. A 2D (plane-strain) body is taken as a
slab one lattice spacing thick (V = area x dx) and a 1D body as a rod of cross-section dx^2
(V = length x dx^2) for the flaw count, so the same material parameters serve all dimensions.

``flaw_model = "probabilistic"`` (:func:`seed_probabilistic`; kernels/physics/damage.py) lists no
flaws: each particle of flaw volume V_p = V / N gets its weakest flaw from the Weibull law of its
own volume, x ~ Exp(1) the expected number of flaws at or below it and
    eps_min = (x / (k V_p))^(1/m),
stored as the pair (eps_min, x): 2 numbers per particle (8 bytes in float32). The weakest flaw of
any M particles then has the law of a volume M V_p, P(eps_min > eps) = exp(-k M V_p eps^m), at
every resolution (the static strength's size effect V^(-1/m) of Weibull 1939), and the count
above eps_min follows in closed form on the device, unbounded (Owen et al.'s resolution-aware,
probabilistic flaws in Spheral's ProbabilisticDamageModel).

Seeding is vectorised (batches of random draws, a per-particle minimum for the first draws, one
sort of unique keys to group the flaws by particle) and reproducible from the scenario's seed:
the same seed gives the same flaws on every device (the draws are made on the host with NumPy's
PCG64).
"""

from __future__ import annotations

import dataclasses

import numpy as np

#: Random draws made at a time where only some particles' flaws are kept (``keep``: a decomposed
#: run's rank): bounds the host memory of the draws to a few times 8 bytes a draw of this, whatever
#: the body's size. The draws are the whole body's all the same: NumPy's Generator continues one
#: stream across calls (a bounded integer's 32-bit halves are buffered in the bit generator), so
#: calls of sizes adding up to n give the numbers, in order, of one call of size n.
CHUNK = 1 << 16


@dataclasses.dataclass
class Flaws:
    """Flaw thresholds of all particles in compressed-row form.

    Attributes:
        offsets: (N + 1,) int64; particle i owns thresholds[offsets[i]:offsets[i + 1]].
        thresholds: (N_f,) float64 activation strains (-), ascending within each particle.
    """

    offsets: np.ndarray
    thresholds: np.ndarray

    @property
    def count(self) -> np.ndarray:
        """Number of flaws per particle, n_tot."""
        return np.diff(self.offsets)

    @property
    def lowest(self) -> np.ndarray:
        """The lowest activation strain of each particle (inf where it has no flaw)."""
        out = np.full(len(self.offsets) - 1, np.inf)
        has = self.count > 0
        out[has] = self.thresholds[self.offsets[:-1][has]]
        return out


def seed_body(n: int, volume: float, k: float, m: float, rng: np.random.Generator,
              factor: float = 1.0, keep: tuple[int, int] | None = None, chunk: int = CHUNK) -> Flaws:
    """Seed the flaws of one brittle body of ``n`` particles and volume ``volume`` (m^3):
    round(``factor`` N_c) flaws, N_c the number that gives every particle one (``factor`` >= 1).
    With ``keep`` = (lo, hi): the same draws, made ``chunk`` at a time, and of their flaws those of
    the particles lo .. hi - 1 only (the flaws of a decomposed run's rank,
    sphwarp/parallel/start.py; offsets of hi - lo + 1): the host holds the kept flaws and a flag a
    particle (1 byte), never the body's N ln N draws."""
    if factor < 1.0:
        raise ValueError(f"flaw factor must be at least 1, got {factor}")
    if n == 0:
        return Flaws(np.zeros(1, dtype=np.int64), np.zeros(0))
    if keep is not None:
        return _seed_body_kept(n, volume, k, m, rng, factor, keep, chunk)
    draws: list[np.ndarray] = []
    covered = np.zeros(n, dtype=bool)
    total = 0
    while not covered.all():
        # Expected remaining draws to cover the rest: ~ n ln(uncovered) + n; draw that many.
        missing = int(n - covered.sum())
        batch = _batch(n, missing)
        idx = rng.integers(0, n, size=batch)
        draws.append(idx)
        covered[idx] = True
        total += batch
    idx = np.concatenate(draws)
    # Stop at the flaw that covers the last uncovered particle: the largest of the particles'
    # first draws (an unbuffered minimum per particle, O(draws); np.unique would sort them).
    first = np.full(n, idx.size, dtype=np.int64)
    np.minimum.at(first, idx, np.arange(idx.size, dtype=np.int64))
    n_flaws = _dealt(int(first.max()) + 1, factor)
    if n_flaws > idx.size:  # (factor > 1: deal on with the same rule, from the same stream)
        idx = np.concatenate([idx, rng.integers(0, n, size=n_flaws - idx.size)])
    idx = idx[:n_flaws]
    return _grouped(idx, _threshold(np.arange(1, n_flaws + 1, dtype=np.float64), k, volume, m), n)


def _batch(n: int, missing: int) -> int:
    """The draws of the next batch while ``missing`` of ``n`` particles have no flaw: the
    expected number that covers them, about n ln(missing) + n."""
    return int(n * (np.log(missing) + 1.0)) + 16


def _dealt(covering: int, factor: float) -> int:
    """The flaws dealt: the first ``covering`` draws give every particle one; ``factor`` > 1 deals
    on with the same rule to round(factor covering)."""
    return max(covering, int(round(factor * covering))) if factor > 1.0 else covering


def _threshold(j: np.ndarray, k: float, volume: float, m: float) -> np.ndarray:
    """The activation strain of flaw number ``j`` (1-based, float64) of a body of ``volume`` (m^3):
    eps_j = (j / (k V))^(1/m), each from its own j."""
    return (j / (k * volume)) ** (1.0 / m)


def _grouped(idx: np.ndarray, eps: np.ndarray, n: int) -> Flaws:
    """Flaws of thresholds ``eps`` dealt to particles ``idx`` (in [0, n)), in dealing order,
    grouped by particle (ascending within each)."""
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(idx, minlength=n), out=offsets[1:])
    return Flaws(offsets, eps[_order_by_particle(idx, n)])


def _seed_body_kept(n: int, volume: float, k: float, m: float, rng: np.random.Generator, factor: float,
                    keep: tuple[int, int], chunk: int) -> Flaws:
    """:func:`seed_body`'s flaws of the particles ``keep`` = (lo, hi), its draws made ``chunk`` at a
    time: the batches of the same sizes from the same stream, each particle's first cover found
    as they come (the draw that covers the last particle ends the dealing, as the largest first
    draw does there), and of each chunk the kept draws' particles and places (4 bytes each); then
    each chunk's flaws, their thresholds computed from their numbers, put into their particles'
    rows in dealing order (a counting sort): about 16 bytes a kept flaw at the peak."""
    lo, hi = keep
    covered = np.zeros(n, dtype=bool)
    n_covered, made, covering = 0, 0, 0  # particles with a flaw, draws made, the covering draw + 1
    firsts: list[int] = []  # per chunk: its first draw,
    places: list[np.ndarray | None] = []  # the kept draws' places in it,
    owners: list[np.ndarray | None] = []  # their particles (from lo)

    def deal(size: int) -> None:
        nonlocal n_covered, made, covering
        while size > 0:
            idx = rng.integers(0, n, size=min(chunk, size))
            if not covering:
                fresh = np.flatnonzero(~covered[idx])
                if fresh.size:
                    new, first = np.unique(idx[fresh], return_index=True)
                    covered[new] = True
                    n_covered += new.size
                    if n_covered == n:
                        covering = made + int(fresh[first].max()) + 1
            mine = np.flatnonzero((idx >= lo) & (idx < hi))
            firsts.append(made)
            places.append(mine.astype(np.int32))
            owners.append((idx[mine] - lo).astype(np.int32))
            made += idx.size
            size -= idx.size

    while not covering:
        deal(_batch(n, n - n_covered))
    n_flaws = _dealt(covering, factor)
    if n_flaws > made:
        deal(n_flaws - made)
    kept = hi - lo
    cuts = [int(np.searchsorted(at, n_flaws - first)) for first, at in zip(firsts, places)]
    offsets = np.zeros(kept + 1, dtype=np.int64)
    for part, cut in zip(owners, cuts):
        particle, count = np.unique(part[:cut], return_counts=True)
        offsets[1 + particle] += count
    np.cumsum(offsets, out=offsets)
    cursor = offsets[:-1].copy()  # each particle's next free row
    eps = np.empty(int(offsets[-1]))
    for c, (first, cut) in enumerate(zip(firsts, cuts)):
        owner, at = owners[c][:cut], places[c][:cut]
        owners[c] = places[c] = None  # (let go as placed)
        if owner.size == 0:
            continue
        order = _order_by_particle(owner, kept)  # (within the chunk, in dealing order)
        owner = owner[order]
        runs = np.flatnonzero(np.concatenate([[True], owner[1:] != owner[:-1]]))  # each particle's first
        sizes = np.diff(np.append(runs, owner.size))
        rank = np.arange(owner.size) - np.repeat(runs, sizes)
        eps[cursor[owner] + rank] = _threshold((first + at[order]).astype(np.float64) + 1.0, k, volume, m)
        cursor[owner[runs]] += sizes
    return Flaws(offsets, eps)


def seed_probabilistic(n: int, volume: float, k: float, m: float, rng: np.random.Generator,
                       keep: tuple[int, int] | None = None, chunk: int = CHUNK) -> Flaws:
    """The probabilistic flaws of one brittle body of ``n`` particles and volume ``volume`` (m^3):
    per particle the pair (eps_min, x), x = k V_p eps_min^m ~ Exp(1), V_p = volume / n. With
    ``keep`` = (lo, hi): the same draws, made ``chunk`` at a time, the pairs of the particles
    lo .. hi - 1 kept (offsets of hi - lo + 1)."""
    if n == 0:
        return Flaws(np.zeros(1, dtype=np.int64), np.zeros(0))
    if keep is None:
        x = rng.standard_exponential(n)
    else:
        parts, made = [np.zeros(0)], 0
        while made < n:
            got = rng.standard_exponential(min(chunk, n - made))
            parts.append(got[min(max(keep[0] - made, 0), got.size):min(max(keep[1] - made, 0), got.size)])
            made += got.size
        x = np.concatenate(parts)
    eps_min = (x / (k * volume / n)) ** (1.0 / m)
    return Flaws(np.arange(0, 2 * x.size + 1, 2, dtype=np.int64), np.column_stack([eps_min, x]).ravel())


def _order_by_particle(idx: np.ndarray, n: int) -> np.ndarray:
    """The stable argsort of ``idx`` (particle of each flaw, in [0, n)): flaw indices grouped by
    particle, ascending within each (so the thresholds stay ascending per particle). Sorts the
    unique keys idx n_f + j, which NumPy's SIMD sort does several times faster than a stable
    argsort; falls back to that where the keys would overflow 63 bits."""
    m = idx.size
    if m and n > (2**62) // m:
        return np.argsort(idx, kind="stable")
    key = idx.astype(np.int64)  # (built in place: 16 bytes a flaw at most besides idx)
    key *= m
    key += np.arange(m, dtype=np.int64)
    key.sort()
    key %= m
    return key


def concatenate(parts: list[Flaws]) -> Flaws:
    """Join per-body flaw sets in particle order."""
    offsets = [np.zeros(1, dtype=np.int64)]
    base = 0
    for f in parts:
        offsets.append(f.offsets[1:] + base)
        base += int(f.offsets[-1])
    return Flaws(np.concatenate(offsets), np.concatenate([f.thresholds for f in parts]) if parts else np.zeros(0))


def flaw_volume(n: int, dx: float, dimension: int, particle_volume: float) -> float:
    """The body volume (m^3) used for flaw statistics (see the module docstring)."""
    extent = n * particle_volume  # m^d
    return extent * dx ** (3 - dimension)
