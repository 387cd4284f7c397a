"""Device code of the overlapped step of a decomposed run (sphwarp/parallel/engine.py
``RankStepper.step_overlapped``): which rows of the neighbour list the velocity-gradient loop can
evaluate before the ghosts are refreshed, and the packed data of the ghost rows.

A row of the stored list (kernels/neighbors/neighbor_list.py: row ``rw`` is particle ``owner[rw]``)
is *interior* when its particle is owned (slot < ``n_owned``: a rank stores its owned particles
first, then its ghosts), the list holds it in full (count <= capacity: no grid scan) and none of
its neighbours is a ghost. Such a row's velocity gradient reads only owned particles' data of the
new step (begin_step's packed positions, h, half-step velocities and m/rho), which the rank has
before the exchange ends. The pair loops skip a row whose count exceeds the capacity (it is the
scan kernel's, kernels/neighbors/traversal.py), so two copies of the counts split one launch of
the unchanged list kernel into two: ``count_interior`` (the interior rows' counts, the others
``SKIP``) before the exchange, ``count_boundary`` (the other rows') after it. The scan kernel keeps
the true counts and evaluates the overflowing rows after the exchange, as in a step without the
overlap, so every row is computed once, from the same entries in the same order: the same bits.

The list may be rebuilt after the early rows have run (its skin is checked after the exchange,
with the ghosts' new positions): the list build counts its builds (``build_count``), and where
the count moved since the last split (``seen``), ``count_boundary`` is every row's true count, so
the rows are evaluated again from the new list; the interior rows are then found anew from it.
"""

import functools
from types import SimpleNamespace

import warp as wp

from sphwarp.kernels.device.types import module_name, real_types

#: A count the pair loops take for a row they do not hold (larger than any capacity).
SKIP = 2 ** 31 - 1


@functools.cache
def build(precision: str) -> SimpleNamespace:
    T = real_types(precision)
    Real, vec3 = T.Real, T.vec3
    vec4 = wp.types.vector(4, Real)
    M = module_name("overlap", precision)

    @wp.kernel(module=M)
    def split_rows(count: wp.array(dtype=wp.int32), owner: wp.array(dtype=wp.int32), nbr: wp.array2d(dtype=wp.int32),
                   capacity: int, lanes: int, n_owned: int, build_count: wp.array(dtype=wp.int32),
                   seen: wp.array(dtype=wp.int32), early: int,
                   # in-out
                   interior: wp.array(dtype=wp.int32),
                   # outputs
                   count_interior: wp.array(dtype=wp.int32), count_boundary: wp.array(dtype=wp.int32)):
        """One thread a list row ``rw``, after the list build of an evaluation (module docstring).
        Where the list was built since the last split (``build_count[0] != seen[0]``), ``interior[rw]``
        = 1 if the row is interior (owned, held in full, no neighbour slot >= ``n_owned``), else 0;
        the entries of row ``rw`` lie at ``nbr[c // lanes, lanes rw + c % lanes]``. Then
        ``count_interior[rw]`` = the count for an interior row, else ``SKIP``; ``count_boundary[rw]``
        = ``SKIP`` for an interior row the loop evaluated before the exchange (``early`` = 1 and no
        rebuild since), else the count."""
        rw = wp.tid()
        c = count[rw]
        rebuilt = build_count[0] != seen[0]
        if rebuilt:
            found = int(0)
            if owner[rw] < n_owned and c <= capacity:
                found = int(1)
                for k in range(c):
                    if nbr[k // lanes, lanes * rw + k % lanes] >= n_owned:
                        found = int(0)
            interior[rw] = found
        inner = interior[rw]
        count_interior[rw] = wp.where(inner != 0, c, SKIP)
        count_boundary[rw] = wp.where(inner != 0 and early != 0 and not rebuilt, SKIP, c)

    @wp.kernel(module=M)
    def mark_seen(build_count: wp.array(dtype=wp.int32), seen: wp.array(dtype=wp.int32)):
        """seen[0] = build_count[0] (one thread, after ``split_rows``)."""
        seen[0] = build_count[0]

    @wp.kernel(module=M)
    def pack_rows(first: int, x: wp.array(dtype=vec3), v_half: wp.array(dtype=vec3), h: wp.array(dtype=Real),
                  rho: wp.array(dtype=Real), mass: wp.array(dtype=Real),
                  # outputs
                  packed: wp.array(dtype=vec4)):
        """Rows first, first + 1, ... (one thread each): packed[i] = (x_i, h_i) and packed[n + i] =
        (v_half_i, m_i / rho_i), n = x.shape[0]: what begin_step packs for the velocity-gradient
        loop (kernels/physics/integrate.py), with its correctly rounded quotient, for rows begun
        without it (the ghosts of an overlapped step)."""
        i = first + wp.tid()
        n = x.shape[0]
        xi = x[i]
        vi = v_half[i]
        packed[i] = vec4(xi[0], xi[1], xi[2], h[i])
        packed[n + i] = vec4(vi[0], vi[1], vi[2], mass[i] / rho[i])

    return SimpleNamespace(split_rows=split_rows, mark_seen=mark_seen, pack_rows=pack_rows, SKIP=SKIP)
