"""What a rebuild of a decomposed run costs, by phase (sphwarp/parallel/engine.py ``RankEngine.rebuild``).

    mpiexec -n 2 python benchmarks/studies/mpi_rebuild.py [--device cpu|cuda] [--dx 1e-3] [--rebuilds 5]
                                                          [--steps 3] [--precision float32] [--cut] [--shift 1]
                                                          [--dump FILE.npz] [--compare FILE.npz]

The 3D basalt bullet (scenarios/basalt_bullet_300_3d.toml; about 1.3e5 particles at dx = 1 mm,
1.0e6 at 0.5 mm) started over the ranks as the CLI starts it (every rank makes its own block of
particles: sphwarp/parallel/start.py), then: ``--steps`` steps and one rebuild untimed (kernel
loading), then ``--rebuilds`` times ``--steps`` steps followed by a forced rebuild (migration by
box, a new cut where the counts are out of balance, the ghosts, the rank's device arrays and
stepper); ``--cut``: a new cut at every timed rebuild; ``--shift``: the cut between two ranks
moved before every timed rebuild by that many halo widths, alternately up and down, so that the
particles in between migrate. Printed: the particles that migrated, the seconds per rebuild by
phase (the engine's ``rebuild_phases``, engine.py ``REBUILD_PHASES``: ``rows`` what the host
reads of the owned particles, ``migrate`` their migration by box, ``cut`` the counts and any new
cut with its migration, ``ghosts`` their selection and exchange, ``arrays`` the new device arrays,
``stepper`` the new stepper, ``exchange`` the new halo exchange; a commit before the phases were
split prints one ``build``) on rank 0 and the largest over the ranks; the wall time of the first
step after a rebuild (the neighbour list built anew) and of the later steps.
``--dump`` writes the final state fields in the scenario's particle order; ``--compare`` prints
their largest difference from an earlier dump, relative to each field's largest value (0: the
same bits). Run without mpiexec, the script starts itself under mpiexec with ``--ranks`` ranks
(benchmarks/studies/mpi_scaling.py ``find_mpiexec``). ``--device cuda``: one GPU per rank,
cuda:(local rank mod GPU count), so two ranks on a one-GPU machine share it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "basalt_bullet_300_3d.toml"
FIELDS = ("position", "velocity", "density", "internal_energy", "smoothing_length", "deviatoric_stress", "damage",
          "acceleration", "energy_rate")


def engine_on_every_rank(comm, args):
    """Every rank's engine of the bullet, started and initialised as a fresh decomposed run is
    (sphwarp/parallel/simulation.py ``_start``), without rank 0's command loop."""
    from sphwarp.ensemble import rank_device
    from sphwarp.parallel.engine import RankEngine, RunFacts
    from sphwarp.parallel.start import WholeRun, own_rows
    from sphwarp.setup.scenario import load_scenario

    device = rank_device(args.device, comm)
    overrides = [f"bodies.0.dx={args.dx}", f"bodies.1.dx={args.dx}", f'simulation.precision="{args.precision}"']
    if comm.rank == 0:
        whole = WholeRun(load_scenario(SCENARIO, overrides), device, own_block=(0, comm.size))
        facts = comm.bcast(RunFacts.of(whole, fresh=True))
        rows = whole.start_rows
    else:
        facts = comm.bcast(None)
        rows = own_rows(facts.scenario, device, comm.rank, comm.size)
    engine = RankEngine(comm, facts, device)
    engine.start(rows)
    engine.initialize()
    return engine, facts.n_particles


def timed_steps(engine, n: int) -> float:
    """The wall time of ``n`` steps (s), the device's work finished."""
    t = time.perf_counter()
    engine.steps(n)
    engine.clock.read()
    return time.perf_counter() - t


def shift_cut(engine, distance: float) -> None:
    """Move the face between box 0 and the box above it along the cut's axis by ``distance`` (m),
    on every rank alike (two ranks: the boxes still tile space), so that the particles between
    the old and the new face migrate at the next rebuild."""
    boxes = engine.boxes
    for q in range(1, boxes.shape[0]):
        for a in range(3):
            if np.isfinite(boxes[0, 1, a]) and boxes[0, 1, a] == boxes[q, 0, a]:
                boxes[0, 1, a] += distance
                boxes[q, 0, a] += distance
                return


def worker(comm, args) -> None:
    from sphwarp.parallel.engine import REBUILD_PHASES

    t0 = time.perf_counter()
    engine, n_particles = engine_on_every_rank(comm, args)
    setup = time.perf_counter() - t0
    timed_steps(engine, args.steps)  # untimed: kernel loading, the first lists
    comm.barrier()
    engine.rebuild()
    timed_steps(engine, 1)
    before = dict(engine.rebuild_phases)
    count0, total0, migrated0 = engine.decompositions, engine.rebuild_seconds, getattr(engine, "migrated", 0)
    first, later = [], []
    for _ in range(args.rebuilds):
        if args.steps > 1:
            later.append(timed_steps(engine, args.steps - 1) / (args.steps - 1))
        if args.shift:
            shift_cut(engine, args.shift * engine.width * (1 if len(first) % 2 == 0 else -1))
        comm.barrier()  # (the ranks' steps done: no waiting for a slower rank in the phases)
        engine.rebuild(cut=args.cut)
        first.append(timed_steps(engine, 1))
    count = engine.decompositions - count0
    mine = {phase: (engine.rebuild_phases[phase] - before[phase]) / count for phase in REBUILD_PHASES}
    mine["total"] = (engine.rebuild_seconds - total0) / count
    mine["first step"] = float(np.median(first))
    mine["later step"] = float(np.median(later)) if later else float("nan")
    everyone = comm.gather(mine)
    counts = comm.gather((engine.n_owned, engine.n - engine.n_owned, getattr(engine, "migrated", 0) - migrated0))
    fields = engine.gather_outputs("field", FIELDS) if (args.dump or args.compare) else None
    if comm.rank != 0:
        return
    import warp as wp

    print(f"{n_particles} particles over {comm.size} ranks on {engine.const.device} "
          f"({wp.get_device(engine.const.device).name}), {args.precision}, setup {setup:.1f} s; owned/ghosts per rank: "
          + ", ".join(f"{o}/{g}" for o, g, _ in counts) + f"; {count} rebuilds, {args.steps} steps apart; "
          f"{sum(m for _, _, m in counts)} particles migrated", flush=True)
    rows = [*REBUILD_PHASES, "total", "first step", "later step"]
    print("| phase | rank 0 (s) | max over ranks (s) |\n|---|---|---|")
    for name in rows:
        print(f"| {name} | {everyone[0][name]:.4f} | {max(r[name] for r in everyone):.4f} |")
    print("(phases and total: seconds per rebuild; steps: seconds per step, median: the first after a rebuild, "
          "the others)", flush=True)
    if fields is not None:
        order = np.concatenate([g for g, _ in fields])
        values = {k: np.concatenate([v[k] for _, v in fields])[np.argsort(order)] for k in FIELDS}
        if args.dump:
            np.savez(args.dump, **values)
        if args.compare:
            ref = np.load(args.compare)
            for k in FIELDS:
                diff = float(np.abs(values[k] - ref[k]).max() / max(float(np.abs(ref[k]).max()), 1e-300))
                print(f"{k}: largest difference from {args.compare}, relative: {diff:.3g}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cpu", help="cpu or cuda (one GPU per rank, shared where fewer)")
    p.add_argument("--dx", type=float, default=1.0e-3, help="lattice spacing of both bodies (m)")
    p.add_argument("--rebuilds", type=int, default=5, help="timed rebuilds")
    p.add_argument("--steps", type=int, default=3, help="steps before each rebuild")
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--cut", action="store_true", help="cut the particles anew at every timed rebuild")
    p.add_argument("--shift", type=float, default=0.0,
                   help="before each timed rebuild, move the cut by this many halo widths (alternately up and "
                        "down), so that particles migrate (two ranks)")
    p.add_argument("--ranks", type=int, default=2, help="ranks, where the script starts mpiexec itself")
    p.add_argument("--dump", default=None, help="write the final fields here (.npz)")
    p.add_argument("--compare", default=None, help="compare the final fields with this earlier dump (.npz)")
    args = p.parse_args(argv)
    if args.rebuilds < 1 or args.steps < 1:
        sys.exit("--rebuilds and --steps must be at least 1")
    from sphwarp.parallel.comm import world

    comm = world()
    if comm.size > 1:
        worker(comm, args)
        return
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from mpi_scaling import find_mpiexec

    mpiexec, env = find_mpiexec()
    cmd = [mpiexec, "-n", str(args.ranks), sys.executable, str(Path(__file__).resolve()),
           *(argv if argv is not None else sys.argv[1:])]
    sys.exit(subprocess.run(cmd, env=env).returncode)


if __name__ == "__main__":
    main()
