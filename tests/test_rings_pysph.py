"""benchmarks/studies/rings_pysph.py's pairs of initially adjacent particles (the rings' crack
measure, computed where PySPH runs, without sphwarp): the cell search against all pairs."""

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks" / "studies"))

import rings_pysph  # noqa: E402


def test_adjacent_pairs_equal_the_brute_force_search():
    """Two jittered square lattices (dx = 0.5 mm) side by side, each a body: every pair of one
    body closer than 1.5 dx, once, and no pair across the bodies (exact)."""
    rng = np.random.default_rng(3)
    dx = 5e-4
    g = np.stack(np.meshgrid(np.arange(12), np.arange(9)), -1).reshape(-1, 2) * dx
    x = np.concatenate([g, g + [11.5 * dx, 0.0]]) + rng.normal(0.0, 0.15 * dx, (2 * len(g), 2))
    body = np.repeat([0, 1], len(g))
    found = {tuple(p) for p in rings_pysph.adjacent_pairs(x, body, dx)}
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    i, j = np.nonzero((d < 1.5 * dx) & (body[:, None] == body[None]) & (np.arange(len(x))[:, None] < np.arange(len(x))))
    assert found == set(zip(i.tolist(), j.tolist()))
    assert len(found) > 4 * len(x) / 2  # the jittered lattices' 4 to 8 neighbours each
    cross = np.nonzero((d < 1.5 * dx) & (body[:, None] != body[None]))[0]
    assert cross.size > 0  # the bodies touch, yet no cross pair is listed
