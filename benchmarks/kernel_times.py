"""Where the GPU step's time goes, kernel by kernel: the benchmark scenario of bench_devices.py
(the 3D basalt bullet, strength and damage on) stepped with every kernel launched on its own,
under Warp's activity timing (``wp.timing_begin``: CUDA events around each kernel, built-in
kernel, memset and copy, so the hash grid's radix sort is counted too), then the same steps in
the CUDA graphs a run uses, timed whole:

    python3 benchmarks/kernel_times.py --size 1e6 --steps 40

Prints, per activity, ms per step, launches per step and share of the kernels' sum, and the
graph-launched step time beside that sum (the difference is launch gaps and what the graph
saves); writes JSON with ``--out``. CUDA only (on the CPU Warp records no activity timing).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections import defaultdict
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))


def short_name(name: str) -> str:
    """``momentum_energy_list_ec79868f`` (Warp 1.19's activity names) or
    ``module__locals__kernel_hash_cuda_kernel_forward`` (the profiler's) -> ``momentum_energy_list``."""
    base = name.split("__locals__")[-1]
    for tail in ("_cuda_kernel_forward", "_cuda_kernel_backward"):
        if base.endswith(tail):
            base = base[: -len(tail)]
    head, _, digest = base.rpartition("_")  # Warp's launch names end in the module's hash
    if head and len(digest) == 8 and all(c in "0123456789abcdef" for c in digest):
        base = head
    return base


def kernel_times(sim, steps: int) -> dict[str, dict[str, float]]:
    """{activity: {"ms": per step, "launches": per step}} over ``steps`` ungraphed steps."""
    graphs = sim.use_cuda_graphs
    sim.use_cuda_graphs = False
    try:
        wp.synchronize_device(sim.device)
        wp.timing_begin(cuda_filter=wp.TIMING_ALL)
        sim.step(steps)
        results = wp.timing_end()
    finally:
        sim.use_cuda_graphs = graphs
    out: dict[str, dict[str, float]] = defaultdict(lambda: {"ms": 0.0, "launches": 0.0})
    for r in results:
        row = out[short_name(r.name)]
        row["ms"] += r.elapsed / steps
        row["launches"] += 1.0 / steps
    return dict(out)


def graph_step_ms(sim, steps: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        wp.synchronize_device(sim.device)
        t0 = time.perf_counter()
        sim.step(steps)
        wp.synchronize_device(sim.device)
        times.append(1e3 * (time.perf_counter() - t0) / steps)
    return statistics.median(times)


def main(argv=None) -> int:
    from bench_devices import build

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--size", type=float, default=1e6)
    p.add_argument("--precision", default="float32", choices=["float32", "float64"])
    p.add_argument("--steps", type=int, default=40, help="steps timed kernel by kernel (and per graph repeat)")
    p.add_argument("--repeats", type=int, default=5, help="repeats of the graph-launched timing (median)")
    p.add_argument("--out", default=None, help="JSON file for the table")
    args = p.parse_args(argv)
    wp.init()
    if not wp.get_device(args.device).is_cuda:
        print("kernel_times.py: Warp records activity timing on CUDA devices only", file=sys.stderr)
        return 2
    sim = build(args.device, args.precision, args.size, skin=0.1)
    sim.step(10)  # warm-up: compilation, graph capture, the first list builds
    builds0 = sim.stepper.grid.list_builds()
    rows = kernel_times(sim, args.steps)
    builds = (sim.stepper.grid.list_builds() - builds0) / args.steps
    whole = graph_step_ms(sim, args.steps, args.repeats)
    total = sum(r["ms"] for r in rows.values())
    d = wp.get_device(args.device)
    print(f"{d.name}, {args.precision}, {sim.n_particles:,} particles, {args.steps} steps, "
          f"{builds:.3f} list builds per step")
    print("| activity | ms per step | launches per step | share |")
    print("|---|---|---|---|")
    for name, r in sorted(rows.items(), key=lambda kv: -kv[1]["ms"]):
        print(f"| `{name}` | {r['ms']:.4f} | {r['launches']:.2f} | {100 * r['ms'] / total:.1f} % |")
    print(f"| sum of the activities | {total:.3f} | | |")
    print(f"| whole step in CUDA graphs (median of {args.repeats} x {args.steps} steps) | {whole:.3f} | | |")
    if args.out:
        Path(args.out).write_text(json.dumps({
            "device_name": d.name, "precision": args.precision, "particles": sim.n_particles, "steps": args.steps,
            "list_builds_per_step": builds, "activities": rows, "sum_ms": total, "graph_step_ms": whole,
            "warp": wp.config.version}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
