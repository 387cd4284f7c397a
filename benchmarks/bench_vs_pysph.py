"""sphwarp against PySPH on the colliding-rings case (Gray, Monaghan & Swift 2001), same machine.

    python benchmarks/bench_vs_pysph.py [--steps 500] [--threads 2] [--device cpu]

PySPH runs its own example (pysph.examples.solid_mech.rings: 17,592 particles, dt = 1e-8 s,
cubic spline, h = 1.5 dx, artificial stress, XSPH, a predictor-corrector with two evaluations
per step) with ``--openmp`` on ``--threads`` threads; sphwarp runs scenarios/colliding_rings.toml
(the same rings, dx and h; its lattice is centred, so the count differs slightly; one rate
evaluation per step) on one CPU thread (Warp's CPU backend is serial) or on CUDA.
Reports particle-steps per second of each, per core used, and the ratio. Needs ``pip install pysph``.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_pysph(steps: int, threads: int) -> dict:
    import pysph.examples.solid_mech.rings as rings

    work = Path(tempfile.mkdtemp(prefix="pysph_rings_"))
    src = Path(rings.__file__).read_text()
    # numpy 2 rejects '%g' % array in one of the example's prints: format the first element.
    src = src.replace("% (pa.G, pa.E, pa.nu))", "% (pa.G[0], pa.E[0], pa.nu[0]))")
    script = work / "rings.py"
    script.write_text(src)
    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    cmd = [sys.executable, str(script), "--openmp", "--max-steps", str(steps), "--tf", "1.0", "-d",
           str(work / "out"), "--disable-output", "--pfreq", str(10 * steps)]
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"PySPH failed:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}")
    n = int(re.search(r"with (\d+) particles", p.stdout).group(1))
    took = re.search(r"Run took: ([0-9.]+) secs", p.stdout)
    run_s = float(took.group(1)) if took else wall
    shutil.rmtree(work, ignore_errors=True)
    return {"code": "PySPH", "particles": n, "steps": steps, "run_s": run_s, "threads": threads,
            "particle_steps_per_s": n * steps / run_s, "per_core": n * steps / run_s / threads}


def run_sphwarp(steps: int, device: str) -> dict:
    import warp as wp

    from sphwarp.simulation import Simulation

    sim = Simulation.from_file(ROOT / "scenarios" / "colliding_rings.toml", device=device)
    sim.step(2)  # compile and (on CUDA) capture outside the timing
    wp.synchronize_device(sim.device)
    t0 = time.perf_counter()
    sim.step(steps)
    wp.synchronize_device(sim.device)
    run_s = time.perf_counter() - t0
    n = sim.n_particles
    return {"code": "sphwarp", "device": sim.device.name, "particles": n, "steps": steps, "run_s": run_s,
            "threads": 1, "particle_steps_per_s": n * steps / run_s, "per_core": n * steps / run_s}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=500)
    p.add_argument("--threads", type=int, default=os.cpu_count() or 1)
    p.add_argument("--device", default="cpu")
    p.add_argument("--skip-pysph", action="store_true")
    p.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "vs_pysph.json"))
    args = p.parse_args(argv)
    rows = [run_sphwarp(args.steps, args.device)]
    if not args.skip_pysph:
        rows.append(run_pysph(args.steps, args.threads))
    for r in rows:
        print(f"{r['code']:8s} {r['particles']:6d} particles, {r['steps']} steps, {r['run_s']:.2f} s, "
              f"{r['particle_steps_per_s']:.3g} particle-steps/s, {r['per_core']:.3g} per core ({r['threads']} thread(s))")
    if len(rows) == 2:
        print(f"ratio sphwarp/PySPH: {rows[0]['particle_steps_per_s'] / rows[1]['particle_steps_per_s']:.2f} "
              f"overall, {rows[0]['per_core'] / rows[1]['per_core']:.2f} per core")
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M:%S"), "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
