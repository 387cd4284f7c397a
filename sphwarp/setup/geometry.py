"""Particle generation: lattices, primitive shapes, mesh fill, initial velocity fields.

All positions are ``(N, 3)`` float64 arrays in metres; in 1D and 2D the unused components are 0.

Lattices (``dx`` is the nearest-neighbour distance in m):

- ``"cubic"``: points at cell centres of a square/cubic grid of spacing ``dx``;
  particle volume ``dx**d`` (length in 1D, area in 2D).
- ``"hexagonal"``: in 2D a triangular lattice, rows ``dx*sqrt(3)/2`` apart, alternate rows
  shifted by ``dx/2``; particle area ``sqrt(3)/2 dx**2``. In 3D hexagonal close packing
  (ABAB stacking of triangular layers ``dx*sqrt(2/3)`` apart, B layer shifted by
  ``(dx/2, dx*sqrt(3)/6)``); particle volume ``dx**3/sqrt(2)``. In 1D it equals ``"cubic"``.
- ``"rings"``: concentric rings about the centre of a circle or ring (2D) or the axis of a cylinder
  (3D), no other shape: ``round((outer - inner) / dx)`` rings of equal width w, ring k at radius
  r_k = inner + (k + 1/2) w with ``round(2 pi r_k / dx)`` equally spaced points (ring k turned by
  0.618 k of a point, so that no radial line holds a point of every ring); a cylinder has
  ``round(length / dx)`` layers of equal thickness t, each turned by half a point against the one
  below. A particle's volume is its share of its ring, 2 pi r_k w / n_k (times t in 3D), so the
  masses add up to the shape's exactly; nominally ``dx**d``. Its particles have no preferred
  direction in the plane of the rings, where a cubic lattice's rows are channels along which the
  material flows under large radial spreading (the Taylor bar's impact face,
  benchmarks/studies/taylor_study.py).

Shapes are pydantic models from :mod:`sphwarp.setup.scenario` or plain dicts with the same keys
(``type`` plus the fields listed in :func:`fill_shape`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
import warp as wp

LATTICES = ("cubic", "hexagonal", "rings")
#: The shapes the "rings" lattice fills.
RING_SHAPES = ("circle", "ring", "cylinder")
#: Ring k of the "rings" lattice starts RING_TURN * k of a point spacing round, so that no radial
#: line holds a point of every ring.
RING_TURN = 0.618
SHAPE_DIMENSIONS = {
    "segment": 1, "rectangle": 2, "circle": 2, "ring": 2,
    "box": 3, "sphere": 3, "cylinder": 3, "mesh": 3,
}
_MISSING = object()


def _get(obj: Any, key: str, default: Any = _MISSING) -> Any:
    """Read field ``key`` of a model (attribute, or ``key_`` for names like ``min``) or a dict."""
    if isinstance(obj, Mapping):
        value = obj.get(key, obj.get(key + "_", _MISSING))
    else:
        value = getattr(obj, key, getattr(obj, key + "_", _MISSING))
    if value is _MISSING or value is None:
        if default is _MISSING:
            raise ValueError(f"{_get_type(obj, '?')}: missing field '{key}'")
        return default
    return getattr(value, "value", value)  # enums -> their value


def _get_type(obj: Any, default: Any = _MISSING) -> str:
    t = obj.get("type", default) if isinstance(obj, Mapping) else getattr(obj, "type", default)
    if t is _MISSING:
        raise ValueError(f"shape/velocity spec without 'type': {obj!r}")
    return str(getattr(t, "value", t))


def _vec3(v: Any) -> np.ndarray:
    """A scalar or a sequence of up to 3 numbers -> float64 3-vector padded with zeros."""
    a = np.atleast_1d(np.asarray(v, dtype=np.float64)).ravel()
    if a.size > 3:
        raise ValueError(f"expected at most 3 components, got {a.size}: {v!r}")
    return np.concatenate([a, np.zeros(3 - a.size)])


def _check(dimension: int, lattice: str) -> None:
    if dimension not in (1, 2, 3):
        raise ValueError(f"dimension must be 1, 2 or 3, got {dimension}")
    if lattice not in LATTICES:
        raise ValueError(f"unknown lattice '{lattice}', expected one of {LATTICES}")


def _spacing(dx: float, dimension: int, lattice: str) -> np.ndarray:
    """Row/layer spacing per axis (m): dx along x; sqrt(3)/2 dx and sqrt(2/3) dx for hexagonal (rings:
    the nominal cubic spacing)."""
    if lattice != "hexagonal" or dimension == 1:
        return np.full(dimension, dx)
    return np.array([dx, dx * math.sqrt(3.0) / 2.0, dx * math.sqrt(2.0 / 3.0)][:dimension])


def particle_volume(dx: float, dimension: int, lattice: str = "cubic") -> float:
    """Volume per particle (m, m^2 or m^3): dx^d cubic, sqrt(3)/2 dx^2 and dx^3/sqrt(2) hexagonal; dx^d
    nominally for rings (each particle's own: :func:`fill_shape_volumes`)."""
    _check(dimension, lattice)
    return float(np.prod(_spacing(dx, dimension, lattice)))


def _lattice(origin: np.ndarray, counts: list[int], dx: float, dimension: int,
             lattice: str, rows: tuple[int, int] | None = None) -> np.ndarray:
    """Lattice with ``counts[k]`` rows along axis k starting at ``origin`` (the box corner); with
    ``rows`` = (a, b) only the points of rows a .. b - 1 along axis 0 (the slowest in the order).

    Cubic: x_k = origin_k + (i + 0.5) dx. Hexagonal: row j of layer k has x offset
    (0.25 + 0.5 ((j + k) % 2)) dx, y = (j + 0.5 -+ 1/6) dy for layers A/B (3D) or (j + 0.5) dy (2D).
    The box [origin, origin + counts * spacing] contains every point. Each point is computed from
    its own indices alone, so the rows of a part are the whole lattice's to the bit.
    """
    s = _spacing(dx, dimension, lattice)
    counts = [max(int(n), 0) for n in counts[:dimension]]
    first, end = (0, counts[0]) if rows is None else rows
    axes = [np.arange(first, end, dtype=np.float64)] + [np.arange(n, dtype=np.float64) for n in counts[1:]]
    idx = np.meshgrid(*axes, indexing="ij")
    idx = np.stack([g.ravel() for g in idx], axis=1)
    frac = idx + 0.5
    if lattice == "hexagonal" and dimension >= 2:
        layer = idx[:, 2] if dimension == 3 else np.zeros(len(idx))
        frac[:, 0] = idx[:, 0] + 0.25 + 0.5 * ((idx[:, 1] + layer) % 2)
        if dimension == 3:
            frac[:, 1] += np.where(layer % 2 == 0, -1.0, 1.0) / 6.0
    out = np.zeros((len(idx), 3))
    out[:, :dimension] = origin[:dimension] + frac * s
    return out


@dataclasses.dataclass(frozen=True)
class Slabs:
    """A shape's particles cut into slabs across the slowest axis of its lattice (a row of lattice
    points along axis 0; on the ``"rings"`` lattice one ring of one layer), so that a part of the
    particle order is made without the rest (a decomposed run's rank: sphwarp/setup/build.py
    ``block_particles``).

    Attributes:
        generated: (slabs,) int64, the lattice points slab k makes before the shape keeps its own
            (bounds the memory of a :attr:`make`; the particle count where nothing is cut away).
        make: ``make(a, b)`` -> (positions (n, 3) m, volumes (n,) m^d) of the particles of slabs
            a .. b - 1, in the particle order; ``make(0, count)`` is :func:`fill_shape_volumes`, and
            the parts of any cut, put together, are it to the bit.
    """

    generated: np.ndarray
    make: Callable[[int, int], tuple[np.ndarray, np.ndarray]]

    @property
    def count(self) -> int:
        return int(self.generated.size)


def _row_slabs(origin: np.ndarray, counts: list[int], dx: float, dimension: int, lattice: str,
               keep: Callable[[np.ndarray], np.ndarray] | None = None) -> Slabs:
    """The rows along axis 0 of :func:`_lattice` (``origin``, ``counts``) as slabs, ``keep``
    (points -> the points of the shape, in their order) applied to each."""
    counts = [max(int(n), 0) for n in counts[:dimension]]
    volume = particle_volume(dx, dimension, lattice)

    def make(a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        pts = _lattice(origin, counts, dx, dimension, lattice, rows=(a, b))
        if keep is not None:
            pts = keep(pts)
        return pts, np.full(len(pts), volume)

    return Slabs(np.full(counts[0], math.prod(counts[1:]), dtype=np.int64), make)


def lattice_points(lo, hi, dx: float, dimension: int, lattice: str = "cubic") -> np.ndarray:
    """Points (m) filling the box [lo, hi] (length-3 sequences, m) with a lattice of spacing dx (m).

    Per axis there are ``round((hi - lo) / spacing)`` rows (spacing = dx for cubic), so a box of
    length 0.5 at dx = 0.01 gets exactly 50 points per axis. Only the first ``dimension``
    components of lo and hi are used.
    """
    slabs = _box_slabs(lo, hi, dx, dimension, lattice)
    return slabs.make(0, slabs.count)[0]


def _box_slabs(lo, hi, dx: float, dimension: int, lattice: str,
               keep: Callable[[np.ndarray], np.ndarray] | None = None) -> Slabs:
    """:func:`lattice_points` of the box [lo, hi] (m) as slabs, ``keep`` applied to each."""
    _check(dimension, lattice)
    if lattice == "rings":
        raise ValueError(f"lattice 'rings' fills only the shapes {', '.join(RING_SHAPES)}, not a box")
    lo, hi = _vec3(lo), _vec3(hi)
    counts = [int(round(n)) for n in (hi - lo)[:dimension] / _spacing(dx, dimension, lattice)]
    return _row_slabs(lo, counts, dx, dimension, lattice, keep)


def _centred_lattice(center: np.ndarray, half: np.ndarray, dx: float, dimension: int,
                     lattice: str) -> tuple[np.ndarray, list[int]]:
    """The origin (m) and row counts of a lattice covering center +- half (m), point-symmetric
    about ``center`` (:func:`_lattice`'s arguments).

    Cubic: even row counts, so the centre sits on a cell corner (points at c + (i + 0.5) dx).
    Hexagonal: even row count in y (2D) or odd in y and even in z (3D) keeps point symmetry.
    """
    s = _spacing(dx, dimension, lattice)
    counts = [2 * int(math.ceil(h / sk)) + 2 for h, sk in zip(half[:dimension], s)]
    if lattice == "hexagonal" and dimension == 3:
        counts[1] += 1
    origin = center.copy()
    origin[:dimension] -= 0.5 * np.array(counts) * s
    return origin, counts


def fill_shape(shape: Any, dx: float, dimension: int, lattice: str = "cubic",
               device: str | None = None) -> np.ndarray:
    """Particle positions (N, 3) in m filling ``shape`` with a lattice of spacing ``dx`` (m).

    Shape types and fields (lengths in m):
    ``segment{start,end}`` (1D), ``rectangle{min,max}``, ``circle{center,radius}``,
    ``ring{center,inner_radius,outer_radius}`` (2D), ``box{min,max}``, ``sphere{center,radius}``,
    ``cylinder{center,radius,length,axis}`` (3D, ``center`` at mid-length, axis "x"/"y"/"z"),
    ``mesh{file,scale,offset}`` (3D, a closed triangle surface read by meshio; vertices are
    scaled, then offset). Boxes use :func:`lattice_points`; curved shapes use a lattice
    point-symmetric about their centre and keep points with r < radius (ring: inner <= r < outer);
    a mesh keeps bounding-box lattice points inside the surface (winding number, Warp on
    ``device``, "cpu" by default).
    """
    return fill_shape_volumes(shape, dx, dimension, lattice, device)[0]


def fill_shape_volumes(shape: Any, dx: float, dimension: int, lattice: str = "cubic",
                       device: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(positions (N, 3) in m, volumes (N,) in m^d): :func:`fill_shape` and each particle's volume,
    :func:`particle_volume` on the cubic and hexagonal lattices, a share of its ring on ``"rings"``."""
    slabs = shape_slabs(shape, dx, dimension, lattice, device)
    return slabs.make(0, slabs.count)


def shape_slabs(shape: Any, dx: float, dimension: int, lattice: str = "cubic",
                device: str | None = None) -> Slabs:
    """:func:`fill_shape_volumes` of ``shape`` as :class:`Slabs` (a mesh's file is read here)."""
    _check(dimension, lattice)
    kind = _get_type(shape)
    if kind not in SHAPE_DIMENSIONS:
        raise ValueError(f"unknown shape type '{kind}', expected one of {list(SHAPE_DIMENSIONS)}")
    if SHAPE_DIMENSIONS[kind] != dimension:
        raise ValueError(f"shape '{kind}' is {SHAPE_DIMENSIONS[kind]}D, the scenario is {dimension}D")

    if lattice == "rings":
        return _rings(shape, kind, dx, dimension)
    if kind in ("segment", "rectangle", "box"):
        lo_key, hi_key = ("start", "end") if kind == "segment" else ("min", "max")
        return _box_slabs(_get(shape, lo_key), _get(shape, hi_key), dx, dimension, lattice)
    if kind == "mesh":
        return _mesh_slabs(_get(shape, "file"), _get(shape, "scale", 1.0), _get(shape, "offset", 0.0),
                           dx, lattice, device)

    c = _vec3(_get(shape, "center"))
    if kind == "cylinder":
        axis = _get(shape, "axis", "z")
        k = {"x": 0, "y": 1, "z": 2}.get(str(axis).lower(), axis)
        if k not in (0, 1, 2):
            raise ValueError(f"cylinder axis must be 'x', 'y' or 'z', got {axis!r}")
        radius, length = float(_get(shape, "radius")), float(_get(shape, "length"))
        # Build in a local frame with the axis along local z; the axial row count is exact.
        perm = [(k + 1) % 3, (k + 2) % 3, k]  # local axis j -> global axis perm[j]
        s = _spacing(dx, 3, lattice)
        counts = [2 * int(math.ceil(radius / sk)) + 2 for sk in s[:2]] + [int(round(length / s[2]))]
        if lattice == "hexagonal":
            counts[1] += 1
        local_c = c[perm]

        def inside_cylinder(local: np.ndarray) -> np.ndarray:
            local = local[np.hypot(local[:, 0] - local_c[0], local[:, 1] - local_c[1]) < radius]
            pts = np.empty_like(local)
            pts[:, perm] = local
            return pts

        return _row_slabs(local_c - 0.5 * np.array(counts) * s, counts, dx, 3, lattice, inside_cylinder)

    if kind == "ring":
        inner, outer = float(_get(shape, "inner_radius")), float(_get(shape, "outer_radius"))
    else:
        inner, outer = 0.0, float(_get(shape, "radius"))

    def inside_ring(pts: np.ndarray) -> np.ndarray:
        r = np.linalg.norm(pts - c, axis=1)
        return pts[(r >= inner) & (r < outer)]

    return _row_slabs(*_centred_lattice(c, np.full(3, outer), dx, dimension, lattice), dx, dimension, lattice,
                      inside_ring)


def _rings(shape: Any, kind: str, dx: float, dimension: int) -> Slabs:
    """The ``"rings"`` lattice of a circle, ring or cylinder (module docstring) as slabs of one ring
    of one layer each, layer by layer: positions (m) and volumes (m^d)."""
    if kind not in RING_SHAPES:
        raise ValueError(f"lattice 'rings' fills only the shapes {', '.join(RING_SHAPES)}, not a {kind}")
    c = _vec3(_get(shape, "center"))
    if kind == "ring":
        inner, outer = float(_get(shape, "inner_radius")), float(_get(shape, "outer_radius"))
    else:
        inner, outer = 0.0, float(_get(shape, "radius"))
    n_rings = max(int(round((outer - inner) / dx)), 1)
    width = (outer - inner) / n_rings
    if kind == "cylinder":
        axis = _get(shape, "axis", "z")
        k = {"x": 0, "y": 1, "z": 2}.get(str(axis).lower(), axis)
        if k not in (0, 1, 2):
            raise ValueError(f"cylinder axis must be 'x', 'y' or 'z', got {axis!r}")
        length = float(_get(shape, "length"))
        n_layers = max(int(round(length / dx)), 1)
        thickness = length / n_layers
    else:
        k, n_layers, thickness = 2, 1, 1.0
    perm = [(k + 1) % 3, (k + 2) % 3, k]  # local axis j -> global axis perm[j]
    local_c = c[perm]
    radii = [inner + (ring + 0.5) * width for ring in range(n_rings)]
    points = [max(int(round(2.0 * math.pi * r / dx)), 1) for r in radii]

    def make(a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        pts, vols = [np.zeros((0, 3))], [np.zeros(0)]
        for slab in range(a, b):
            layer, ring = divmod(slab, n_rings)
            z = local_c[2] - 0.5 * length + (layer + 0.5) * thickness if kind == "cylinder" else local_c[2]
            r, n = radii[ring], points[ring]
            angle = 2.0 * math.pi * (np.arange(n) + 0.5 * (layer % 2) + RING_TURN * ring) / n
            pts.append(np.stack([local_c[0] + r * np.cos(angle), local_c[1] + r * np.sin(angle),
                                 np.full(n, z)], axis=1))
            vols.append(np.full(n, 2.0 * math.pi * r * width * thickness / n))
        local = np.concatenate(pts)
        out = np.empty_like(local)
        out[:, perm] = local
        if dimension == 2:
            out[:, 2] = 0.0
        return out, np.concatenate(vols)

    return Slabs(np.tile(np.array(points, dtype=np.int64), n_layers), make)


class MeshError(ValueError):
    """A mesh file that is not a usable closed triangle surface (the message says why)."""


@wp.kernel
def _inside_kernel(mesh: wp.uint64, points: wp.array(dtype=wp.vec3), max_dist: float,
                   inside: wp.array(dtype=wp.int32)):
    i = wp.tid()
    q = wp.mesh_query_point_sign_winding_number(mesh, points[i], max_dist, 2.0, 0.5)
    inside[i] = wp.where(q.result and q.sign < 0.0, 1, 0)


def read_mesh(file, scale=1.0, offset=0.0) -> tuple[np.ndarray, np.ndarray]:
    """Triangles of a surface mesh file (any meshio format): (vertices (V, 3) m, triangles (T, 3)).

    Vertices are multiplied by ``scale`` (scalar or 3-vector) and then shifted by ``offset`` (m).
    Raises :class:`MeshError` (a ValueError) for a file meshio cannot read, one without triangles,
    with fewer than the 4 triangles of the smallest closed surface, or with non-finite vertices.
    """
    import contextlib
    import io
    import warnings

    import meshio

    said = io.StringIO()
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(said), contextlib.redirect_stderr(said):
            warnings.simplefilter("ignore")  # meshio's format sniffing (STL) warns on text it misreads
            m = meshio.read(file)
    except (Exception, SystemExit) as err:  # meshio raises ReadError, ValueError... and exits on some files
        text = str(err).strip() if not isinstance(err, SystemExit) else ""
        detail = (text or said.getvalue().strip() or type(err).__name__).splitlines()[0]
        raise MeshError(f"meshio cannot read it as a surface mesh ({detail})") from None
    tris = [np.asarray(b.data) for b in m.cells if b.type == "triangle"]
    if not tris:
        kinds = sorted({b.type for b in m.cells})
        raise MeshError(f"it holds {len(m.points)} vertices and no triangle cells"
                        + (f" (cells: {', '.join(kinds)})" if kinds else ""))
    tris = np.concatenate(tris)
    if len(tris) < 4:
        raise MeshError(f"it holds {len(tris)} triangle(s); a closed surface needs at least 4")
    verts = np.asarray(m.points, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] < 3 or not np.all(np.isfinite(verts)):
        raise MeshError("its vertices are not finite 3D points")
    if tris.min() < 0 or tris.max() >= len(verts):
        raise MeshError("its triangles index vertices that do not exist")
    verts = verts[:, :3]
    verts = verts * np.broadcast_to(np.asarray(scale, dtype=np.float64), 3) + _vec3(offset)
    return verts, tris.astype(np.int32)


def points_inside_mesh(points: np.ndarray, verts: np.ndarray, tris: np.ndarray,
                       device: str | None = None) -> np.ndarray:
    """Boolean mask of ``points`` (N, 3) inside the triangle surface (generalised winding number >= 0.5)."""
    device = device or "cpu"
    mesh = wp.Mesh(points=wp.array(verts, dtype=wp.vec3, device=device),
                   indices=wp.array(tris.ravel(), dtype=wp.int32, device=device),
                   support_winding_number=True)
    span = np.vstack([points, verts])
    max_dist = 2.0 * float(np.linalg.norm(span.max(axis=0) - span.min(axis=0))) + 1.0
    inside = wp.zeros(len(points), dtype=wp.int32, device=device)
    wp.launch(_inside_kernel, dim=len(points), device=device,
              inputs=[mesh.id, wp.array(points, dtype=wp.vec3, device=device), max_dist],
              outputs=[inside])
    return inside.numpy().astype(bool)


def _mesh_slabs(file, scale, offset, dx: float, lattice: str, device: str | None) -> Slabs:
    """The bounding-box lattice points inside a mesh surface, as slabs (the file read once)."""
    verts, tris = read_mesh(file, scale, offset)

    def inside_mesh(pts: np.ndarray) -> np.ndarray:
        return pts if len(pts) == 0 else pts[points_inside_mesh(pts, verts, tris, device)]

    return _box_slabs(verts.min(axis=0), verts.max(axis=0), dx, 3, lattice, inside_mesh)


def initial_velocity(spec: Any, positions: np.ndarray) -> np.ndarray:
    """Initial velocities (N, 3) in m/s at ``positions`` (N, 3) in m.

    ``spec`` is ``None`` (at rest), a list of up to 3 numbers (constant, zero-padded), or an
    object/dict with ``type``:
    ``constant{value}`` (m/s); ``linear{origin, gradient, offset}``: v = gradient @ (x - origin)
    + offset, gradient a 3x3 (or smaller, zero-padded) matrix in 1/s; ``radial{center, rate}``:
    v = rate (x - center), rate in 1/s.
    """
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    if spec is None:
        return np.zeros_like(x)
    if hasattr(spec, "evaluate"):  # a validated scenario model (sphwarp/setup/scenario.py)
        return np.asarray(spec.evaluate(x), dtype=np.float64)
    if not isinstance(spec, Mapping) and not hasattr(spec, "type"):
        return np.broadcast_to(_vec3(spec), x.shape).copy()
    kind = _get_type(spec)
    if kind == "constant":
        return np.broadcast_to(_vec3(_get(spec, "value")), x.shape).copy()
    if kind == "linear":
        g = np.atleast_2d(np.asarray(_get(spec, "gradient"), dtype=np.float64))
        if g.shape[0] > 3 or g.shape[1] > 3:
            raise ValueError(f"linear velocity gradient must be at most 3x3, got {g.shape}")
        grad = np.zeros((3, 3))
        grad[: g.shape[0], : g.shape[1]] = g
        return (x - _vec3(_get(spec, "origin", 0.0))) @ grad.T + _vec3(_get(spec, "offset", 0.0))
    if kind == "radial":
        return float(_get(spec, "rate")) * (x - _vec3(_get(spec, "center", 0.0)))
    raise ValueError(f"unknown initial velocity type '{kind}', expected constant, linear or radial")


def bounds(positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned bounding box (lo, hi) of ``positions`` (N, 3), in m."""
    x = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    return x.min(axis=0), x.max(axis=0)
