#!/usr/bin/env bash
# One GPU session (see benchmarks/RESULTS.md): the test suite on CUDA, the device benchmark and
# the GPU-scale cases, each bounded in time, results written to $OUT as they come.
# Usage (on the device machine, after Warp is installed): bash benchmarks/gpu_session.sh SECONDS
budget=${1:-480}
export PYTHONUNBUFFERED=1 RERUN_ANALYTICS=0
start=$(date +%s)
left() { echo $(( budget - ($(date +%s) - start) )); }
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv > "$OUT/gpu.txt"
timeout $(( $(left) * 35 / 100 )) python3 -m pytest -q -n 14 -p no:cacheprovider tests/ -rs > "$OUT/pytest_gpu.log" 2>&1
tail -3 "$OUT/pytest_gpu.log"
timeout $(( $(left) * 45 / 100 )) python3 benchmarks/bench_devices.py --devices cuda:0 --sizes 1e4,1e5,1e6,4e6,1e7 \
    --precisions float32,float64 --steps 10 --repeats 5 --out "$OUT/bench.json" > "$OUT/bench.log" 2>&1
tail -14 "$OUT/bench.log"
timeout $(( $(left) - 15 )) python3 benchmarks/gpu_cases.py --out "$OUT/cases" --cases nakamura,taylor,rings,rod > "$OUT/cases.log" 2>&1
tail -12 "$OUT/cases.log"
