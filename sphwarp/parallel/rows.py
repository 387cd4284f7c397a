"""Particles on the host as they travel between ranks: one dict of NumPy columns per set.

A set's columns are its global ids ``gid`` (int64: the particle's index in the scenario's order),
the model's per-particle arrays (:data:`MODEL_ROWS`), every state field (``STATE_FIELDS``: damage,
flaw activations, plastic strain, distension, the rates, ... everything a step carries) and the
optional ones the run holds (``OPTIONAL_STATE_FIELDS``: the damage tensor of tensor damage), the
particles' flaws as ``flaw_count`` (int64, per particle) with ``flaws`` (their activation strains,
concatenated in particle order), and ``has_flaws`` (int8: 1 where the particle has flaws). Ghosts
travel without flaws (``flaw_count`` 0) but with their ``has_flaws`` (what the crack front reads of
a neighbour). Between ranks the sets go as bytes (:func:`pack`, :func:`unpack`: one buffer, no
pickling), whose layout every rank derives from its own columns (the same on every rank of a run).
"""

from __future__ import annotations

import numpy as np

from sphwarp.stepping.state import OPTIONAL_STATE_FIELDS, STATE_FIELDS

#: the model's per-particle arrays a rank holds for each of its particles (``order`` holds the gid)
MODEL_ROWS = ("mass", "material_id", "body_id", "spacing", "art_offset", "constraint_mask", "constraint_velocity")
ROW_NAMES = ("gid", *MODEL_ROWS, *STATE_FIELDS, "flaw_count", "has_flaws")


def names(rows: dict) -> tuple[str, ...]:
    """The per-particle columns of ``rows``: :data:`ROW_NAMES`, then the optional state fields it holds."""
    return ROW_NAMES + tuple(name for name in OPTIONAL_STATE_FIELDS if name in rows)


def size(rows: dict) -> int:
    return int(rows["gid"].shape[0])


def take(rows: dict, sel: np.ndarray, flaws: bool = True) -> dict:
    """The particles ``sel`` (a boolean mask or indices, in that order) of ``rows``; without
    ``flaws``, none (ghosts)."""
    idx = np.flatnonzero(sel) if np.asarray(sel).dtype == bool else np.asarray(sel, dtype=np.int64)
    out = {name: rows[name][idx] for name in names(rows)}
    if flaws:
        out["flaws"] = rows["flaws"][flaw_index(rows["flaw_count"], idx)]
    else:
        out["flaw_count"] = np.zeros(idx.size, dtype=np.int64)
        out["flaws"] = rows["flaws"][:0]
    return out


def flaw_index(flaw_count: np.ndarray, idx: np.ndarray) -> np.ndarray:
    """Where the flaws of the particles ``idx`` lie in the concatenated flaws of particles with
    ``flaw_count`` flaws each: the particles' runs one after the other, in the order of ``idx``."""
    counts = flaw_count[idx].astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(flaw_count, dtype=np.int64)])[idx]
    first = np.cumsum(counts) - counts  # where each particle's run begins in the result
    return np.repeat(starts - first, counts) + np.arange(int(counts.sum()), dtype=np.int64)


def concat(sets: list[dict]) -> dict:
    """The sets one after the other (at least one set)."""
    return {name: np.concatenate([s[name] for s in sets]) for name in (*names(sets[0]), "flaws")}


def layout(rows: dict) -> list[tuple[str, np.dtype, tuple[int, ...]]]:
    """The columns of ``rows`` as :func:`pack` writes them: (name, dtype, shape of one particle's
    value), the per-particle columns (:func:`names`), then ``flaws``."""
    return [(name, rows[name].dtype, rows[name].shape[1:]) for name in (*names(rows), "flaws")]


_PAD = np.zeros(8, dtype=np.uint8)


def pack(sets: list[dict | None]) -> tuple[np.ndarray, np.ndarray]:
    """The sets (None: an empty one) as one byte buffer for comm.py ``alltoallv``: set after set,
    each its particle count (int64), then its columns (:func:`layout`) one after the other, each
    column's bytes contiguous and padded to a multiple of 8 (so that every column is aligned);
    and the bytes of each set (int64; 0 for an empty set)."""
    chunks, counts = [], []
    for s in sets:
        if s is None or size(s) == 0:
            counts.append(0)
            continue
        cols = [np.array([size(s)], dtype=np.int64).view(np.uint8)]
        for name, _, _ in layout(s):
            col = np.ascontiguousarray(s[name]).reshape(-1).view(np.uint8)
            cols += [col, _PAD[:-col.size % 8]]
        chunks.extend(cols)
        counts.append(sum(c.size for c in cols))
    buffer = np.concatenate(chunks) if chunks else np.empty(0, dtype=np.uint8)
    return buffer, np.array(counts, dtype=np.int64)


def unpack(buffer: np.ndarray, counts: np.ndarray, template: dict) -> list[dict | None]:
    """The sets :func:`pack` wrote (``counts`` bytes each; None where 0), with the columns of
    ``template`` (rows of the same run: the same columns, dtypes and shapes on every rank). The
    columns are views of ``buffer``."""
    cols = layout(template)
    out, at = [], 0
    for nbytes in (int(c) for c in counts):
        if nbytes == 0:
            out.append(None)
            continue
        data = buffer[at:at + nbytes]
        at += nbytes
        k = int(data[:8].view(np.int64)[0])
        s, pos = {}, 8
        for name, dt, shape in cols:
            n = int(s["flaw_count"].sum()) if name == "flaws" else k
            nb = dt.itemsize * n * int(np.prod(shape, dtype=np.int64))
            s[name] = data[pos:pos + nb].view(dt).reshape((n, *shape))
            pos += nb + (-nb % 8)
        if pos != nbytes:
            raise ValueError(f"a particle message of {nbytes} bytes holds {pos}: the ranks' columns differ")
        out.append(s)
    return out


def of_simulation(sim) -> dict:
    """Every particle of a one-device :class:`~sphwarp.simulation.Simulation` (in its slot order,
    the gid its ``model.order``)."""
    m = sim.model
    rows = {"gid": m.order.numpy().astype(np.int64)}
    rows.update({name: getattr(m, name).numpy() for name in MODEL_ROWS})
    rows.update({name: arr.numpy() for name, arr in sim.state.arrays().items()})
    offsets = m.flaw_offsets.numpy().astype(np.int64)
    rows["flaw_count"] = np.diff(offsets)
    rows["flaws"] = m.flaw_thresholds.numpy()[:offsets[-1]]
    rows["has_flaws"] = (rows["flaw_count"] > 0).astype(np.int8)
    return rows
