"""PySPH's colliding-rings example with and without its XSPH, measured as sphwarp's rings are
(issue 32.5: does PySPH's own setup need XSPH to keep the rings intact at dx = 0.5 mm?).

    # the run (PySPH in its own environment: pip install pysph; OpenMP on the cores there are)
    python benchmarks/studies/rings_pysph.py run --out OUT --xsph 0.0 [--t-end 3e-4] [--python PY]
    # the measure of every output of a run, as benchmarks/studies/rings_study.py prints sphwarp's
    python benchmarks/studies/rings_pysph.py measure OUT [--python PY]

``run`` writes a copy of PySPH's example (``pysph.examples.solid_mech.rings``, PySPH 1.0b2) with
``ElasticSolidsScheme``'s XSPH factor set (the example takes the scheme's default 0.5 and offers no
switch), the end time set and one line that formats an array with ``%g`` (which NumPy 2 rejects)
printing the array as it is; nothing else changes (dx = 0.5 mm, h = 1.5 dx, artificial stress 0.3,
alpha = beta = 1, dt = 1e-8 s, 17,592 particles). It runs with ``--openmp`` and writes every 1,000
steps (10 us). About 40 minutes to 0.3 ms on 2 cores.

``measure`` prints a JSON line per output: the time (us), the largest separation of initially
adjacent particles over 2h (pairs of one ring closer than 1.5 dx at the start, the metric of
tests/test_solid_cases.py and rings_study.py; above 1 the two no longer see each other: a crack),
the kinetic energy (J/m) and the gap between the rings (m). PySPH's arrays keep their order in a
serial run; the rings are the two halves of the array, as the example concatenates them.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: the example's lines this study changes, and what they become
PATCHES = (
    ("self.tf = 5e-5", "self.tf = {t_end!r}"),
    ("dim=2)\n        s.configure_solver", "dim=2, xsph_eps={xsph!r})\n        s.configure_solver"),
    ("pfreq=500", "pfreq=1000"),
    ("Poisson's ratio =%g\"", "Poisson's ratio =%s\""),
    ("G = %g, Young's modulus = %g", "G = %s, Young's modulus = %s"),
)


def patched_example(python: str, xsph: float, t_end: float) -> str:
    """The source of PySPH's rings example with :data:`PATCHES` applied (each must match once)."""
    path = subprocess.run([python, "-c", "import pysph.examples.solid_mech.rings as r; print(r.__file__)"],
                          check=True, capture_output=True, text=True).stdout.strip()
    source = Path(path).read_text()
    for old, new in PATCHES:
        if source.count(old) != 1:
            raise SystemExit(f"PySPH's rings example changed: {old!r} found {source.count(old)} times in {path}")
        source = source.replace(old, new.format(xsph=xsph, t_end=t_end))
    return source


def adjacent_pairs(x, body, dx: float):
    """(P, 2) index pairs of particles of one body closer than 1.5 dx (2D positions ``x``, m), found
    by binning into cells 1.5 dx wide and comparing each cell with itself and its 8 neighbours."""
    import numpy as np

    reach = 1.5 * dx
    cell = np.floor(x / reach).astype(np.int64)
    cell -= cell.min(axis=0)
    key = cell[:, 0] * (cell[:, 1].max() + 3) + cell[:, 1]
    order = np.argsort(key, kind="stable")
    found = []
    for ox in (-1, 0, 1):
        for oy in (-1, 0, 1):
            other = (cell[:, 0] + ox) * (cell[:, 1].max() + 3) + cell[:, 1] + oy
            lo = np.searchsorted(key[order], other, "left")
            hi = np.searchsorted(key[order], other, "right")
            for i in np.flatnonzero(hi > lo):
                j = order[lo[i]:hi[i]]
                j = j[(j > i) & (body[j] == body[i])]
                j = j[np.linalg.norm(x[j] - x[i], axis=1) < reach]
                found.extend((i, k) for k in j)
    return np.array(found, dtype=np.int64).reshape(-1, 2)


def measure(out: Path) -> list[dict]:
    """The rows described in the module docstring, one per PySPH output file of ``out``."""
    import numpy as np
    from pysph.solver.utils import load

    files = sorted(out.glob("*.npz"), key=lambda f: int(f.stem.split("_")[-1]))
    first = load(str(files[0]))["arrays"]["solid"]
    n = first.x.size
    body = (np.arange(n) >= n // 2).astype(np.int32)
    dx = float(np.sqrt(first.m[0]))  # the example's m = dx^2 (rho = 1)
    x0 = np.stack([first.x, first.y], axis=1)
    pairs = adjacent_pairs(x0, body, dx)
    two_h = 2.0 * float(first.h[0])
    rows = []
    for f in files:
        data = load(str(f))
        pa, t = data["arrays"]["solid"], float(data["solver_data"]["t"])
        x = np.stack([pa.x, pa.y], axis=1)
        sep = float(np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1).max()) / two_h
        rows.append({"t_us": round(t * 1e6, 2), "sep_2h": round(sep, 4),
                     "ke": round(0.5 * float(np.sum(pa.m * (pa.u ** 2 + pa.v ** 2))), 3),
                     "gap": float(pa.x[body == 1].min() - pa.x[body == 0].max())})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run PySPH's example with the XSPH factor given")
    r.add_argument("--out", type=Path, required=True)
    r.add_argument("--xsph", type=float, default=0.0, help="ElasticSolidsScheme's xsph_eps (the example's: 0.5)")
    r.add_argument("--t-end", type=float, default=3e-4)
    r.add_argument("--python", default=sys.executable, help="the Python that has PySPH")
    q = sub.add_parser("measure", help="the separation, energy and gap of every output of a run")
    q.add_argument("out", type=Path)
    q.add_argument("--python", default=None, help="measure with this Python (one that has PySPH)")
    args = p.parse_args(argv)
    if args.command == "run":
        args.out.mkdir(parents=True, exist_ok=True)
        script = args.out / "rings_patched.py"
        script.write_text(patched_example(args.python, args.xsph, args.t_end))
        return subprocess.run([args.python, str(script), "--openmp", "-d", str(args.out / "output")]).returncode
    if args.python:
        return subprocess.run([args.python, __file__, "measure", str(args.out)]).returncode
    out = args.out / "output" if (args.out / "output").is_dir() else args.out
    for row in measure(out):
        print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
