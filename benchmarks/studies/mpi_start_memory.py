"""Peak memory of a decomposed run's start on each rank: rank 0 building the whole run and dealing
its particles out (``whole``: a one-device Simulation on rank 0, sphwarp/parallel/simulation.py's
scatter) against every rank making its own particles (``own``: sphwarp/parallel/start.py, what
``python -m sphwarp run --ranks N`` does), the one-rank run (``one``) for scale, and the host
setup alone on every rank (``setup``: start.py ``host_setup`` and ``block_rows`` of the rank's
block, no engine).

    python benchmarks/studies/mpi_start_memory.py [--ranks 2] [--dx 1e-3] [--precision float32]
                                                  [--steps 2] [--device cpu] [--modes one,whole,own,setup]
                                                  [--set KEY=VALUE ...]
    python benchmarks/studies/mpi_start_memory.py --as-rank 7/8 --dx 2.5e-4    # one rank's setup, no MPI

The 3D basalt bullet (scenarios/basalt_bullet_300_3d.toml: about 1.3e5 particles at dx = 1 mm,
N ~ 1.28e5 (1 mm / dx)^3; explicit flaws in the target, about ln N + 1 a particle). Each mode is
its own job (mpiexec -n RANKS; ``one``: no MPI); each rank reports its peak resident set
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``: the process's high-water mark, Warp's host
arrays included, which tracemalloc does not see) after the imports and the kernel modules'
loading (a throw-away 2-particle-per-body run, or for ``setup`` a coarse host setup), after the
start, and after ``--steps`` steps; ``setup`` reports the tracemalloc peak of the host setup
(NumPy's arrays: what start.py holds) and its seconds instead. ``--as-rank r/R`` runs the
``setup`` of rank r of R in this process without MPI (the same blocks as R ranks would make), to
reach run sizes whose R ranks would not fit this machine at once. ``--set`` overrides a scenario
key as the CLI's does (e.g. ``--set 'materials.basalt.base="basalt"' --set materials.basalt.weibull_k=0``:
no flaws, to tell the particles' bytes from the flaws'). One JSON line per mode and rank, then a
table (MiB).
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mpi_scaling import SCENARIO, find_mpiexec  # noqa: E402


def _peak_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # (Linux: KiB)


def setup_peaks(args, rank: int, size: int) -> dict:
    """The host setup of rank ``rank`` of ``size`` (start.py ``host_setup`` and ``block_rows``):
    its tracemalloc peak (MiB), the resident peak before and after (MiB), its seconds."""
    from sphwarp.parallel.start import block_rows, host_setup
    from sphwarp.setup.scenario import load_scenario

    precision = f'simulation.precision="{args.precision}"'
    coarse = load_scenario(SCENARIO, ["bodies.0.dx=2e-3", "bodies.1.dx=8e-3", precision, *args.overrides])
    block_rows(host_setup(coarse, args.device, (rank, size)), args.precision)  # (the imports, Warp's modules)
    scenario = load_scenario(SCENARIO, [f"bodies.0.dx={args.dx}", f"bodies.1.dx={args.dx}", precision, *args.overrides])
    before = _peak_mib()
    tracemalloc.start()
    start = time.perf_counter()
    setup = host_setup(scenario, args.device, (rank, size))
    rows = block_rows(setup, args.precision)
    seconds = time.perf_counter() - start
    traced = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    return {"rank": rank, "particles": setup.n, "block": list(setup.keep), "flaws": int(rows["flaws"].size),
            "imports_mib": round(before, 1), "setup_traced_mib": round(traced, 1), "final_mib": round(_peak_mib(), 1),
            "setup_s": round(seconds, 2)}


def worker(args) -> None:
    from sphwarp import Simulation
    from sphwarp.ensemble import rank_device
    from sphwarp.parallel.comm import world
    from sphwarp.parallel.simulation import DistributedSimulation, serve
    from sphwarp.parallel.start import WholeRun
    from sphwarp.setup.scenario import load_scenario

    comm = world()
    if args.mode == "setup":
        rows = comm.gather(setup_peaks(args, comm.rank, comm.size))
        if comm.rank == 0:
            for row in rows:
                row.update(mode=args.mode, ranks=comm.size)
                print(json.dumps(row), flush=True)
        return
    device = rank_device(args.device, comm)
    overrides = [f"bodies.0.dx={args.dx}", f"bodies.1.dx={args.dx}", f'simulation.precision="{args.precision}"',
                 *args.overrides]
    warm = Simulation.from_file(SCENARIO, overrides=[f"bodies.0.dx={4 * args.dx}", f"bodies.1.dx={10 * args.dx}",
                                                     f'simulation.precision="{args.precision}"', *args.overrides],
                                device=device)
    warm.step(2)  # (the kernel modules loaded: the same on every rank and mode)
    del warm
    before = _peak_mib()
    if comm.size > 1 and comm.rank != 0:
        serve(comm, device)
        peaks = None
    else:
        if args.mode == "one":
            run = Simulation.from_file(SCENARIO, overrides=overrides, device=device)
        elif args.mode == "whole":
            run = DistributedSimulation(Simulation.from_file(SCENARIO, overrides=overrides, device=device), comm)
        else:
            run = DistributedSimulation(WholeRun(load_scenario(SCENARIO, overrides), device, (0, comm.size)), comm)
        started = _peak_mib()
        run.step(args.steps)
        run.clock.read()
        peaks = {"particles": run.n_particles, "start_mib": round(started, 1), "steps_mib": round(_peak_mib(), 1)}
        if comm.size > 1:
            run.close()
    rows = comm.gather({"rank": comm.rank, "imports_mib": round(before, 1), "final_mib": round(_peak_mib(), 1)})
    if comm.rank == 0:
        for row in rows:
            row.update(mode=args.mode, ranks=comm.size)
            if row["rank"] == 0:
                row.update(peaks)
            print(json.dumps(row), flush=True)


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ranks", type=int, default=2)
    p.add_argument("--dx", type=float, default=1.0e-3)
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--steps", type=int, default=2)
    p.add_argument("--device", default="cpu")
    p.add_argument("--modes", default="one,whole,own,setup", help="which jobs to run (comma-separated)")
    p.add_argument("--as-rank", default=None, metavar="r/R", help="the setup of rank r of R here, without MPI")
    p.add_argument("--set", action="append", default=[], dest="overrides", metavar="KEY=VALUE",
                   help="a scenario override (repeatable)")
    p.add_argument("--mode", default=None, help=argparse.SUPPRESS)
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return []
    if args.as_rank:
        rank, size = (int(v) for v in args.as_rank.split("/"))
        row = setup_peaks(args, rank, size)
        row.update(mode="setup", ranks=size)
        print(json.dumps(row), flush=True)
        _table([row])
        return [row]
    mpiexec, env = find_mpiexec()
    rows = []
    for mode in args.modes.split(","):
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--mode", mode, "--dx", str(args.dx),
               "--precision", args.precision, "--steps", str(args.steps), "--device", args.device,
               *[f"--set={o}" for o in args.overrides]]
        if mode != "one":
            cmd = [mpiexec, "-n", str(args.ranks), *cmd]
        done = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=tempfile.gettempdir())
        if done.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
        for line in done.stdout.splitlines():
            if line.startswith("{"):
                print(line, flush=True)
                rows.append(json.loads(line))
    _table(rows)
    return rows


def _table(rows: list[dict]) -> None:
    print("| mode | ranks | rank | particles | after imports (MiB) | after the start | after the steps "
          "| setup traced (MiB) | setup (s) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['mode']} | {r['ranks']} | {r['rank']} | {r.get('particles', '-')} | {r['imports_mib']} | "
              f"{r.get('start_mib', '-')} | {r.get('steps_mib', r['final_mib'])} | {r.get('setup_traced_mib', '-')} "
              f"| {r.get('setup_s', '-')} |")


if __name__ == "__main__":
    main()
