"""Two MPI ranks sharing one GPU with and without the halo exchange overlapped
(sphwarp/parallel/overlap.py): what the overlap saves a step.

    python benchmarks/studies/mpi_overlap.py [--dx 5e-4] [--steps 60] [--chunk 10]
                                             [--precision float32] [--device cuda] [--order off,on]

The 3D basalt bullet at dx = 0.5 mm (about 1.0e6 particles), float32, on 2 ranks (``mpiexec -n
2``, both on cuda:0), one job per setting of sphwarp/parallel/engine.py ``OVERLAP`` (``--order``),
each as benchmarks/studies/mpi_scaling.py runs it: a chunk untimed, then ``--steps`` steps with
rank 0 timing each (``--per-step``). A row per job: the median ms/step over the steps without a
rebuild (the step itself: a rebuild adds a migration and a new stepper, the same with either
setting), the chunks' median and mean, the share of rank 0's wall time its host spent in the
exchange (with the overlap the device works meanwhile) and in rebuilds, the steps whose interior
velocity gradient ran before the exchange's end; then the largest difference of the final
fields between the settings relative to each field's largest value (0: the overlap changes no
bit) and the saving. Under 4 minutes on an H100 with the kernels compiled (the first job
compiles them); ``--device cpu --dx 2e-3`` runs it here (the overlap gains nothing on the CPU).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import mpi_scaling  # noqa: E402


def main(argv=None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dx", type=float, default=5.0e-4)
    p.add_argument("--steps", type=int, default=60)
    p.add_argument("--chunk", type=int, default=10)
    p.add_argument("--precision", default="float32", choices=("float32", "float64"))
    p.add_argument("--device", default="cuda")
    p.add_argument("--order", default="off,on", help="the settings in the order run, comma-separated")
    p.add_argument("--timeout", type=float, default=280.0, help="seconds per job")
    args = p.parse_args(argv)
    base = Path(tempfile.mkdtemp(prefix="mpi_overlap_"))
    rows = []
    for setting in args.order.split(","):
        (row,) = mpi_scaling.main(["--ranks", "2", "--steps", str(args.steps), "--chunk", str(args.chunk),
                                   "--dx", str(args.dx), "--precision", args.precision, "--device", args.device,
                                   "--timeout", str(args.timeout), "--overlap", setting, "--per-step",
                                   "--fields-dir", str(base / setting)])
        rows.append(dict(row, setting=setting))
    first = np.load(base / rows[0]["setting"] / "fields_2.npz")
    for row in rows:
        this = np.load(base / row["setting"] / "fields_2.npz")
        row["diff_to_first"] = float(max(np.abs(this[k] - first[k]).max() / max(np.abs(first[k]).max(), 1e-300)
                                         for k in mpi_scaling.FIELDS))
    cols = [("setting", "overlap"), ("gpu", "device"), ("particles", "particles"),
            ("ms_per_step_between_rebuilds", "ms/step between rebuilds (median)"),
            ("ms_per_step_median", "ms/step chunks (median)"), ("ms_per_step_mean", "ms/step (mean)"),
            ("exchange_share", "exchange share"), ("rebuild_share", "rebuild share"), ("rebuilds", "rebuilds"),
            ("early_gradient_steps", "early gradient steps"), ("diff_to_first", f"diff to '{rows[0]['setting']}'")]
    print("| " + " | ".join(h for _, h in cols) + " |\n|" + "---|" * len(cols))
    for r in rows:
        print("| " + " | ".join(f"{r[k]:.4g}" if isinstance(r.get(k), float) else str(r.get(k, "-")) for k, _ in cols)
              + " |")
    by = {r["setting"]: r for r in rows}
    if "on" in by and "off" in by:
        on, off = by["on"]["ms_per_step_between_rebuilds"], by["off"]["ms_per_step_between_rebuilds"]
        print(f"overlap saves {off - on:.3f} ms/step between rebuilds ({100 * (off - on) / off:.1f} %)")
    return rows


if __name__ == "__main__":
    main()
