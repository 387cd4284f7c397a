"""Write scenarios/meshes/bullet.stl: a closed triangulated bullet (cylinder + tangent ogive nose).

    python scripts/make_bullet_mesh.py [--segments 24] [--out scenarios/meshes/bullet.stl]

Dimensions in millimetres (the scenario scales by 1e-3): radius R = 5, length 20 of which the
nose is L = 8; the axis is y, the nose tip at the origin pointing to -y, the flat base at
y = 20. The nose is a tangent ogive: an arc of radius rho = (R^2 + L^2) / (2 R) = 8.9 tangent to
the cylinder where they meet, so the radius at distance s behind the tip is
r(s) = sqrt(rho^2 - (L - s)^2) + R - rho for 0 <= s <= L. The surface is a surface of revolution
with ``segments`` facets around the axis, triangles oriented outwards; the script checks
that every edge is shared by exactly two triangles and that the enclosed volume is positive.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

RADIUS, LENGTH, NOSE = 5.0, 20.0, 8.0  # mm


def profile(nose_rings: int = 8, body_rings: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Radius r and axial position y (mm) of the rings from the tip (r = 0) to the base rim."""
    rho = (RADIUS**2 + NOSE**2) / (2.0 * RADIUS)
    # rings closer together near the tip, where the ogive turns fastest
    s = NOSE * (1.0 - np.cos(0.5 * math.pi * np.arange(1, nose_rings + 1) / nose_rings))
    r_nose = np.sqrt(rho**2 - (NOSE - s) ** 2) + RADIUS - rho
    y_body = np.linspace(NOSE, LENGTH, body_rings + 1)[1:]
    r = np.concatenate([r_nose, np.full(body_rings, RADIUS)])
    y = np.concatenate([s, y_body])
    return r, y


def bullet(segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) in mm and outward triangles (T, 3) of the closed bullet surface."""
    r, y = profile()
    theta = 2.0 * math.pi * np.arange(segments) / segments
    tip, base = 0, 1
    verts = [[0.0, 0.0, 0.0], [0.0, LENGTH, 0.0]]
    ring0 = len(verts)
    for rk, yk in zip(r, y):
        verts += [[rk * math.cos(t), yk, rk * math.sin(t)] for t in theta]
    verts = np.array(verts)

    def ring(k: int, j: int) -> int:
        return ring0 + k * segments + j % segments

    tris = []
    for j in range(segments):  # nose tip fan
        tris.append([tip, ring(0, j + 1), ring(0, j)])
    for k in range(len(r) - 1):  # side quads, two triangles each
        for j in range(segments):
            a, b, c, d = ring(k, j), ring(k, j + 1), ring(k + 1, j + 1), ring(k + 1, j)
            tris += [[a, b, c], [a, c, d]]
    last = len(r) - 1
    for j in range(segments):  # flat base fan
        tris.append([base, ring(last, j), ring(last, j + 1)])
    tris = np.array(tris, dtype=np.int64)
    if enclosed_volume(verts, tris) < 0:
        tris = tris[:, ::-1]
    return verts, tris


def enclosed_volume(verts: np.ndarray, tris: np.ndarray) -> float:
    """Divergence theorem: V = sum over triangles of a . (b x c) / 6 (positive if outward)."""
    a, b, c = (verts[tris[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def check_closed(tris: np.ndarray) -> None:
    """Every edge in exactly two triangles, traversed once in each direction."""
    edges = np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if not np.all(counts == 2):
        raise RuntimeError(f"surface not closed: {np.sum(counts != 2)} edges not shared by two triangles")
    directed = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    if len(np.unique(directed, axis=0)) != len(directed):
        raise RuntimeError("triangles are not consistently oriented")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--segments", type=int, default=24, help="facets around the axis")
    p.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "scenarios" / "meshes" / "bullet.stl"))
    args = p.parse_args(argv)
    import meshio

    verts, tris = bullet(args.segments)
    check_closed(tris)
    volume = enclosed_volume(verts, tris)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    meshio.write(out, meshio.Mesh(verts, [("triangle", tris)]), file_format="stl", binary=True)
    print(f"{out}: {len(verts)} vertices, {len(tris)} triangles, enclosed volume {volume:.1f} mm^3")


if __name__ == "__main__":
    main()
