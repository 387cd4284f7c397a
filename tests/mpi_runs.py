"""MPI runs of tests/test_parallel.py that need more than the command line (run under mpiexec):

    mpiexec -n N python tests/mpi_runs.py fail SCENARIO OUT [KEY=VALUE ...]
        the last rank raises in its third chunk of steps (the job must stop with a message);
    mpiexec -n N python tests/mpi_runs.py interrupt SCENARIO OUT CHUNKS [KEY=VALUE ...]
        the run stops as on SIGTERM after CHUNKS chunks (a checkpoint, then RunInterrupted); every
        rank makes its own particles (rank 0 holds no whole-run particles);
    mpiexec -n N python tests/mpi_runs.py recut SCENARIO OUT [KEY=VALUE ...]
        the run (as ``run``) with a cut by count at every rebuild, not only past 10 % imbalance;
    mpiexec -n N python tests/mpi_runs.py firststep SCENARIO OUT [KEY=VALUE ...]
        the run (as ``run``) whose first time step every rank finds bad (the ranks' start);
    mpiexec -n N python tests/mpi_runs.py overlap-on|overlap-off SCENARIO OUT [KEY=VALUE ...]
        the run (as ``run``) with the halo exchange overlapped (sphwarp/parallel/overlap.py) or
        not, on the CPU too; rank 0 reports how many steps overlapped.
    mpiexec -n 2 python tests/mpi_runs.py shift SCENARIO OUT [KEY=VALUE ...]
        the run (as ``run``) with the cut between the two ranks moved by one halo width before
        every rebuild after the start (alternately up and down: the particles in between migrate,
        then the counts call for a new cut), the particles that migrated printed at the end.
"""

import sys

from sphwarp import cli
from sphwarp.errors import RunInterrupted
from sphwarp.parallel import engine
from sphwarp.parallel.comm import world


def fail(scenario: str, out: str, overrides: list[str]) -> int:
    comm = world()
    if comm.rank == comm.size - 1:
        steps, calls = engine.RankEngine.steps, []

        def failing(self, n):
            calls.append(n)
            if len(calls) == 3:
                raise RuntimeError("injected failure")
            return steps(self, n)

        engine.RankEngine.steps = failing
    argv = ["run", scenario, "--out", out, "--no-progress", "--device", "cpu"]
    return cli.main(argv + [a for o in overrides for a in ("--set", o)])


def interrupt(scenario: str, out: str, chunks: int, overrides: list[str]) -> int:
    from sphwarp.parallel.simulation import DistributedSimulation, serve
    from sphwarp.parallel.start import WholeRun
    from sphwarp.setup.scenario import load_scenario
    from sphwarp.run.loop import Interrupt, Observer

    comm = world()
    if comm.rank != 0:
        serve(comm, "cpu")
        return 0
    sim = WholeRun(load_scenario(scenario, overrides), "cpu", own_block=(0, comm.size))
    flag = Interrupt()

    class StopAfter(Observer):
        seen = 0

        def on_chunk(self, sim, clock, diagnostics):
            self.seen += 1
            if self.seen == chunks:
                flag.signal = "SIGTERM"

    with DistributedSimulation(sim, comm) as dist:
        assert dist.whole.state is None and dist.whole.stepper is None  # rank 0 never held the whole run
        try:
            dist.run(out, progress=False, observers=[StopAfter()], interrupt=flag)
        except RunInterrupted:
            return 130
    return 0


def recut(scenario: str, out: str, overrides: list[str]) -> int:
    engine.IMBALANCE = -1.0
    argv = ["run", scenario, "--out", out, "--no-progress", "--device", "cpu"]
    return cli.main(argv + [a for o in overrides for a in ("--set", o)])


def firststep(scenario: str, out: str, overrides: list[str]) -> int:
    import sphwarp.simulation

    sphwarp.simulation.first_step_problem = lambda dt: "the initial time step is bad (injected)"
    argv = ["run", scenario, "--out", out, "--no-progress", "--device", "cpu"]
    return cli.main(argv + [a for o in overrides for a in ("--set", o)])


def overlap(on: bool, scenario: str, out: str, overrides: list[str]) -> int:
    engine.OVERLAP = on
    report = cli._report_decomposition

    def with_overlap(dist):
        report(dist)
        e = dist.engine
        print(f"sphwarp: overlap: {e.overlapped_steps} steps overlapped, {e.early_gradient_steps} with the interior "
              "velocity gradient early", file=sys.stderr)

    cli._report_decomposition = with_overlap
    argv = ["run", scenario, "--out", out, "--no-progress", "--device", "cpu"]
    return cli.main(argv + [a for o in overrides for a in ("--set", o)])


def shift(scenario: str, out: str, overrides: list[str]) -> int:
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks" / "studies"))
    from mpi_rebuild import shift_cut

    rebuild, engines = engine.RankEngine.rebuild, []

    def shifted(self, rows=None, cut=False):
        if self.boxes is not None and rows is None and not cut:
            shift_cut(self, self.width * (1 if self.decompositions % 2 else -1))
        engines[:] = [self]
        return rebuild(self, rows, cut)

    engine.RankEngine.rebuild = shifted
    argv = ["run", scenario, "--out", out, "--no-progress", "--device", "cpu"]
    code = cli.main(argv + [a for o in overrides for a in ("--set", o)])
    comm = world()
    migrated = comm.allreduce([float(engines[0].migrated)] if engines else [0.0])[0]
    if comm.rank == 0:
        print(f"shift: {int(migrated)} particles migrated", file=sys.stderr)
    return code


if __name__ == "__main__":
    mode, scenario, out = sys.argv[1:4]
    if mode == "firststep":
        sys.exit(firststep(scenario, out, sys.argv[4:]))
    if mode == "fail":
        sys.exit(fail(scenario, out, sys.argv[4:]))
    if mode in ("overlap-on", "overlap-off"):
        sys.exit(overlap(mode == "overlap-on", scenario, out, sys.argv[4:]))
    if mode == "recut":
        sys.exit(recut(scenario, out, sys.argv[4:]))
    if mode == "shift":
        sys.exit(shift(scenario, out, sys.argv[4:]))
    sys.exit(interrupt(scenario, out, int(sys.argv[4]), sys.argv[5:]))
