"""Command line: ``python -m sphwarp run|validate|info ...`` — a thin layer over sphwarp.simulation.

Exit status: 0 on success, 2 for bad input (scenario, options, output folder), 3 when a run
stops unstable, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

EXIT_INPUT = 2
EXIT_UNSTABLE = 3
EXIT_INTERRUPTED = 130


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sphwarp",
                                description="SPH simulation of impacts and fracture in solids, on NVIDIA Warp.")
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a scenario")
    run.add_argument("scenario", help="scenario TOML file")
    run.add_argument("--device", default=None, help="cpu, cuda or cuda:N (default: CUDA when present, else CPU)")
    run.add_argument("--out", default=None, help="output folder (default: runs/<scenario name>)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a scenario key, dotted path and TOML value, e.g. simulation.t_end=2e-5")
    run.add_argument("--overwrite", action="store_true", help="replace the output of an earlier run in --out")
    run.add_argument("--progress", dest="progress", action="store_true", default=None,
                     help="show the progress bar even when not on a terminal")
    run.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")

    val = sub.add_parser("validate", help="check a scenario and print it resolved")
    val.add_argument("scenario")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    sub.add_parser("info", help="versions and devices")
    return p


def _fail(message: str, status: int) -> int:
    print(f"error: {message}", file=sys.stderr)
    return status


def cmd_validate(args) -> int:
    from sphwarp.scenario import load_scenario

    scenario = load_scenario(args.scenario, args.overrides)
    sys.stdout.write(scenario.to_toml())
    return 0


def cmd_info(args) -> int:
    import h5py
    import numpy as np
    import warp as wp

    import sphwarp

    wp.init()
    print(f"sphwarp {sphwarp.__version__}")
    print(f"python {sys.version.split()[0]}, numpy {np.__version__}, warp {wp.__version__}, h5py {h5py.__version__}")
    for name in ("meshio", "rerun"):
        try:
            mod = __import__(name)
            print(f"{name} {getattr(mod, '__version__', '?')}")
        except ImportError:
            print(f"{name} not installed")
    for d in wp.get_devices():
        extra = ""
        if d.is_cuda:
            extra = f", {d.total_memory / 2**30:.1f} GiB, sm_{d.arch}"
        print(f"device {d.alias}: {d.name}{extra}")
    print(f"default device: {'cuda:0' if wp.get_cuda_device_count() else 'cpu'}")
    return 0


def cmd_run(args) -> int:
    from sphwarp.output.folder import check_output_folder
    from sphwarp.scenario import load_scenario
    from sphwarp.simulation import Simulation

    scenario = load_scenario(args.scenario, args.overrides)
    out = Path(args.out) if args.out else Path("runs") / scenario.simulation.name
    check_output_folder(out, args.overwrite)  # before any work is done
    t0 = time.perf_counter()
    sim = Simulation(scenario, device=args.device)
    n = sim.n_particles
    mem = n * _bytes_per_particle(sim) / 2**20
    print(f"sphwarp: {scenario.simulation.name}: {n} particles, {sim.dimension}D, {sim.precision}, "
          f"device {sim.device.alias}, about {mem:.1f} MiB of particle data, output {out}", file=sys.stderr)
    sim.run(out_dir=out, progress=args.progress, overwrite=args.overwrite)
    wall = time.perf_counter() - t0
    d = sim.diagnostics()
    print(f"sphwarp: done: t = {d['time']:.6g} s in {d['step']} steps, {wall:.1f} s wall; "
          f"total energy {d['total_energy']:.6g} J; output in {out}", file=sys.stderr)
    return 0


def _bytes_per_particle(sim) -> int:
    arrays = list(sim.state.arrays().values()) * 2 + [sim.model.mass, sim.model.material_id, sim.model.body_id]
    return sum(a.capacity for a in arrays) // max(sim.n_particles, 1)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from sphwarp.output.folder import OutputFolderError
    from sphwarp.scenario import ScenarioError
    from sphwarp.simulation import SimulationError

    try:
        return {"run": cmd_run, "validate": cmd_validate, "info": cmd_info}[args.command](args)
    except ScenarioError as err:
        return _fail(str(err), EXIT_INPUT)
    except OutputFolderError as err:
        return _fail(str(err), EXIT_INPUT)
    except SimulationError as err:
        return _fail(f"the run stopped: {err}", EXIT_UNSTABLE)
    except KeyboardInterrupt:
        return _fail("interrupted", EXIT_INTERRUPTED)


if __name__ == "__main__":
    sys.exit(main())
