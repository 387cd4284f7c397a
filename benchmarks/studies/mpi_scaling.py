"""Strong scaling of one run decomposed over MPI ranks (sphwarp/parallel/): the 3D basalt bullet
(scenarios/basalt_bullet_300_3d.toml, about 1.3e5 particles at dx = 1 mm, 1.0e6 at 0.5 mm)
stepped over 1, 2, ... ranks, on the CPU or on GPUs.

    python benchmarks/studies/mpi_scaling.py [--ranks 1,2] [--steps 20] [--chunk 10] [--dx 1e-3]
                                             [--precision float32] [--device cpu|cuda]
                                             [--overlap auto|on|off] [--per-step]

Each rank count is its own job (``mpiexec -n N``; one rank: the one-device path, no MPI; mpiexec
is found by find_mpiexec below, also where mpi4py and mpich were pip-installed with --target). A
job builds the run, takes one chunk of steps untimed (kernel loading, the first lists), then
times ``--steps`` steps in chunks of ``--chunk`` (the clock read after each, so GPU work is
finished). One JSON line per rank count, then a table: the median and mean wall time per step
over the chunks, speed-up and parallel efficiency against the first rank count, rank 0's owned
and ghost particles, the rebuilds (migration, ghosts) and cuts in the timed steps, the shares of
the timed wall time rank 0 spent in the ghosts' exchange and in rebuilds, and the largest
difference of the final fields from the first rank count's, relative to each field's largest
value (round-off: about 1e-14 in float64, 1e-6 in float32 after a few tens of steps).
Warp runs a CPU kernel on one thread, so N ranks can use N cores; on a machine with fewer free
cores than ranks the ranks share them (say so with the numbers). ``--device cuda``: one GPU per
rank, cuda:(local rank mod GPU count), so ranks share the GPUs of a machine with fewer
(benchmarks/studies/mpi_gpu.py: 2 ranks on one GPU). ``--overlap``: the decomposed step with the
halo exchange overlapped (sphwarp/parallel/overlap.py) or not (auto: on CUDA only, the default of
sphwarp/parallel/engine.py ``OVERLAP``). ``--per-step``: a decomposed job also times its steps
one by one (one call of the engine's ``steps`` each) and gives their median over the steps
without a rebuild on rank 0 (benchmarks/studies/mpi_overlap.py compares the two settings so).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "basalt_bullet_300_3d.toml"
FIELDS = ("position", "velocity", "density", "internal_energy", "deviatoric_stress", "damage")


def _mpich_libs(site: Path) -> Path | None:
    """The folder holding libmpi.so.12 of a pip-installed MPICH: ``lib/`` beside or above the
    folder of mpi4py (``pip install --prefix P``: P/lib); for ``pip install --target DIR``, which
    drops the wheel's lib/ (it installs bin/ only), the lib/ of the mpich wheel in the
    repository's .whl/mpi/, unpacked once into ~/.cache/sphwarp-mpich."""
    for base in [site, *list(site.parents)[:3]]:
        for lib in (base / "lib", base):
            if (lib / "libmpi.so.12").is_file():
                return lib
    import zipfile

    for wheel in sorted((ROOT / ".whl" / "mpi").glob("mpich-*.whl")):
        cache = Path.home() / ".cache" / "sphwarp-mpich" / wheel.stem
        lib = cache / "lib"
        if not (lib / "libmpi.so.12").is_file():
            with zipfile.ZipFile(wheel) as z:
                for info in z.infolist():
                    parts = Path(info.filename).parts
                    if len(parts) > 3 and parts[1:3] == ("data", "lib") and not info.is_dir():
                        target = lib.joinpath(*parts[3:])
                        target.parent.mkdir(parents=True, exist_ok=True)
                        target.write_bytes(z.read(info))
        return lib
    return None


def find_mpiexec() -> tuple[str, dict]:
    """The mpiexec to start ranks with and the environment they need: the one on the PATH, else
    the bin/ of the mpich wheel beside or above mpi4py (``pip install --target DIR``: DIR/bin;
    ``--prefix P``: P/bin), else beside the interpreter; the ranks' mpi4py pointed at that MPICH's
    libmpi where it is not on mpi4py's own search path (``_mpich_libs``)."""
    env = dict(os.environ)
    spec = importlib.util.find_spec("mpi4py")
    if spec is None or spec.origin is None:
        sys.exit("mpi4py is not installed: pip install mpi4py mpich (or sphwarp[mpi])")
    site = Path(spec.origin).resolve().parents[1]  # the folder holding the mpi4py package
    candidates = [base / "bin" / "mpiexec" for base in [site, *list(site.parents)[:3]]]
    candidates += [Path(sys.prefix) / "bin" / "mpiexec", Path.home() / ".local/bin/mpiexec"]
    found = shutil.which("mpiexec")
    if found is None:
        found = next((str(c) for c in candidates if c.is_file()), None)
    if found is None:
        sys.exit(f"no mpiexec on the PATH nor in {', '.join(str(c.parent) for c in candidates)}: pip install mpich")
    if not os.access(found, os.X_OK):  # (a wheel's data files may come without the exec bit)
        os.chmod(found, 0o755)
        for helper in Path(found).parent.glob("hydra_*"):
            os.chmod(helper, 0o755)
    env["PATH"] = str(Path(found).parent) + os.pathsep + env.get("PATH", "")  # (hydra_pmi_proxy beside it)
    if Path(found).resolve().parent != (Path(sys.base_prefix) / "bin").resolve():  # (not the interpreter's own MPICH)
        lib = _mpich_libs(site)
        if lib is not None:
            env.setdefault("MPI4PY_LIBMPI", str(lib / "libmpi.so.12"))
            env["LD_LIBRARY_PATH"] = os.pathsep.join([str(lib), *[p for p in env.get("LD_LIBRARY_PATH", "").split(
                os.pathsep) if p]])
    paths = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(site) not in paths:
        env["PYTHONPATH"] = os.pathsep.join([*paths, str(site)])
    return found, env


def worker(args) -> None:
    import warp as wp

    from sphwarp import Simulation
    from sphwarp.ensemble import rank_device
    from sphwarp.parallel.comm import world
    from sphwarp.parallel import engine
    from sphwarp.parallel.simulation import DistributedSimulation, serve

    engine.OVERLAP = {"auto": None, "on": True, "off": False}[args.overlap]
    step_times = _time_steps_one_by_one(engine) if args.per_step else []
    comm = world()
    device = rank_device(args.device, comm)
    if comm.size > 1 and comm.rank != 0:
        serve(comm, device)
        return
    overrides = [f"bodies.0.dx={args.dx}", f"bodies.1.dx={args.dx}", f'simulation.precision="{args.precision}"']
    t0 = time.perf_counter()
    if comm.size > 1:  # every rank makes its own particles, as the CLI does (sphwarp/parallel/start.py)
        from sphwarp.parallel.start import WholeRun
        from sphwarp.setup.scenario import load_scenario

        sim = WholeRun(load_scenario(SCENARIO, overrides), device, own_block=(0, comm.size))
        run = DistributedSimulation(sim, comm)
    else:
        sim = run = Simulation.from_file(SCENARIO, overrides=overrides, device=device)
    setup = time.perf_counter() - t0
    try:
        run.step(args.chunk)  # untimed: kernel loading, the first lists
        run.clock.read()
        e = run.engine if comm.size > 1 else None
        before = ((e.exchange_seconds, e.rebuild_seconds, e.decompositions, e.cuts, e.early_gradient_steps) if e
                  else None)
        step_times.clear()
        per_step = []
        t = time.perf_counter()
        done = 0
        while done < args.steps:
            k = min(args.chunk, args.steps - done)
            c0 = time.perf_counter()
            run.step(k)
            run.clock.read()  # (the GPU's work finished)
            per_step.append((time.perf_counter() - c0) / k)
            done += k
        wall = time.perf_counter() - t
        np.savez(args.dump, **{name: run.field(name) for name in FIELDS})
        row = {"ranks": comm.size, "device": str(sim.device), "gpu": wp.get_device(sim.device).name,
               "particles": sim.n_particles, "precision": args.precision, "steps": args.steps, "chunk": args.chunk,
               "setup_s": round(setup, 2), "wall_s": round(wall, 3),
               "ms_per_step_median": round(1e3 * statistics.median(per_step), 3),
               "ms_per_step_mean": round(1e3 * wall / args.steps, 3)}
        if e is not None:
            row.update(owned_rank0=e.n_owned, ghosts_rank0=e.n - e.n_owned,
                       rebuilds=e.decompositions - before[2], cuts=e.cuts - before[3],
                       exchange_share=round((e.exchange_seconds - before[0]) / wall, 3),
                       rebuild_share=round((e.rebuild_seconds - before[1]) / wall, 3), overlap=e.overlap,
                       early_gradient_steps=e.early_gradient_steps - before[4])
            calm = [t for t, rebuilt in step_times if not rebuilt]
            if calm:
                row["ms_per_step_between_rebuilds"] = round(1e3 * statistics.median(calm), 3)
    finally:
        if comm.size > 1:
            run.close()
    print(json.dumps(row), flush=True)


def _time_steps_one_by_one(engine) -> list:
    """Make ``RankEngine.steps(n)`` take its steps one call each, timed: the list it returns gets
    (seconds, whether the step rebuilt) per step. A step ends in a host synchronisation (its time
    step's reduction), so its wall time is its device time but for the last launch."""
    import time

    times, steps = [], engine.RankEngine.steps

    def timed(self, n):
        for _ in range(n):
            rebuilds, t = self.decompositions, time.perf_counter()
            steps(self, 1)
            times.append((time.perf_counter() - t, self.decompositions != rebuilds))

    engine.RankEngine.steps = timed
    return times


def table(rows: list[dict]) -> str:
    cols = [("ranks", "ranks"), ("particles", "particles"), ("ms_per_step_median", "ms/step (median)"),
            ("ms_per_step_mean", "ms/step (mean)"), ("speedup", "speed-up"), ("efficiency", "efficiency"),
            ("owned_rank0", "owned r0"), ("ghosts_rank0", "ghosts r0"), ("rebuilds", "rebuilds"),
            ("exchange_share", "exchange share"), ("rebuild_share", "rebuild share"), ("max_rel_diff", "max rel diff")]
    lines = ["| " + " | ".join(h for _, h in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        cells = [f"{r[k]:.3g}" if isinstance(r.get(k), float) else str(r.get(k, "-")) for k, _ in cols]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None, defaults: dict | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--ranks", default="1,2", help="rank counts, comma-separated")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--dx", type=float, default=1.0e-3)
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--device", default="cpu", help="cpu or cuda (one GPU per rank, shared where fewer)")
    p.add_argument("--timeout", type=float, default=None, help="seconds per job")
    p.add_argument("--overlap", default="auto", choices=("auto", "on", "off"),
                   help="the decomposed step's exchange overlapped (auto: on CUDA)")
    p.add_argument("--per-step", action="store_true", help="time a decomposed job's steps one by one")
    p.add_argument("--fields-dir", default=None, help="keep each job's final fields there (fields_N.npz)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--dump", default=None, help=argparse.SUPPRESS)
    p.set_defaults(**(defaults or {}))
    args = p.parse_args(argv)
    if args.worker:
        worker(args)
        return []
    rows = []
    tmp = Path(args.fields_dir) if args.fields_dir else Path(tempfile.mkdtemp(prefix="mpi_scaling_"))
    tmp.mkdir(parents=True, exist_ok=True)
    counts = [int(r) for r in args.ranks.split(",")]
    mpiexec, env = find_mpiexec() if max(counts) > 1 else (None, dict(os.environ))
    for n in counts:
        dump = tmp / f"fields_{n}.npz"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--steps", str(args.steps),
               "--chunk", str(args.chunk), "--dx", str(args.dx), "--precision", args.precision,
               "--device", args.device, "--dump", str(dump), "--overlap", args.overlap]
        if args.per_step:
            cmd.append("--per-step")
        if n > 1:
            cmd = [mpiexec, "-n", str(n), *cmd]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=args.timeout)
        except subprocess.TimeoutExpired:
            sys.exit(f"{' '.join(cmd)} took more than {args.timeout} s")
        if done.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed ({done.returncode}):\n{done.stderr[-4000:]}")
        row = json.loads(done.stdout.strip().splitlines()[-1])
        base = rows[0] if rows else row
        row["speedup"] = round(base["ms_per_step_median"] / row["ms_per_step_median"], 3)
        row["efficiency"] = round(row["speedup"] * base["ranks"] / n, 3)
        first, this = np.load(tmp / f"fields_{base['ranks']}.npz"), np.load(dump)
        row["max_rel_diff"] = float(max(np.abs(this[k] - first[k]).max() / max(np.abs(first[k]).max(), 1e-300)
                                        for k in FIELDS))
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(table(rows), flush=True)
    return rows


if __name__ == "__main__":
    main()
