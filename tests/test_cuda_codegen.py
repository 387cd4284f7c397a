"""CUDA code generation checked without a GPU: every kernel module compiles ahead of time to
PTX for sm_90 (H100) in both precisions, so CUDA-only errors are caught on a CPU-only CI."""

import pytest
import warp as wp

from sphwarp import kernels


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_every_module_compiles_for_sm90(precision, tmp_path):
    wp.init()
    mods = kernels.modules(precision)
    assert len(mods) >= len(kernels.KERNEL_FILES) - 1  # sph_kernel's lone tabulation kernel included
    for module in mods:
        artifacts = wp.compile_aot_module(module, arch=90, module_dir=tmp_path, use_ptx=True)
        assert artifacts and all(p.exists() and p.stat().st_size > 0 for p in artifacts), module.name
        text = artifacts[0].read_text(errors="ignore")
        assert ".target sm_90" in text


@pytest.mark.parametrize("precision", ["float32", "float64"])
def test_list_loops_gather_with_vector_loads(precision, tmp_path):
    """kernels/gather.py: the list kernels read the packed neighbour data with 128-bit loads on
    CUDA (ld.global.nc.v4.f32, or v2.f64 pairs), and the momentum loop reads no per-neighbour
    field one scalar at a time: its PTX has at most the handful of scalar loads of the neighbour
    index, the list count and owner, and the material's shear modulus."""
    import re
    from collections import Counter

    from sphwarp.kernels import density, momentum_energy

    wp.init()
    vector = {"float32": "ld.global.nc.v4.f32", "float64": "ld.global.nc.v2.f64"}[precision]
    for kernel, most_scalar in [
            (momentum_energy.pair_kernels(precision, art=True, hourglass=False, images=False).momentum_energy_list, 8),
            (density.gradient_kernels(precision, images=False).velocity_gradient_list, 8)]:
        ptx = wp.compile_aot_module(kernel.module, arch=90, module_dir=tmp_path / kernel.key, use_ptx=True)[0]
        text = ptx.read_text()
        body = text[text.index(f".entry {kernel.key}"):]
        body = body[:body.index("\n}\n")]
        loads = Counter(re.findall(r"ld\.global[.\w]*", body))
        assert loads[vector] >= 4, (kernel.key, loads)
        scalar = sum(v for k, v in loads.items() if ".v" not in k)
        assert scalar <= most_scalar, (kernel.key, loads)


def test_specialised_momentum_list_kernel_fits_twice_the_warps():
    """The CUDA build without the code of absent terms (the 3D bullet's: artificial stress on,
    no hourglass viscosity, no planes) needs at most 128 registers per thread in float32 with no
    spills, so two blocks of 256 threads (16 warps) share a multiprocessor, against 8 for the
    general build of one kernel with every loop (165 registers; benchmarks/RESULTS.md). Read from
    the cubin NVRTC makes for sm_90 (benchmarks/cubin_info.py), no GPU needed."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import cubin_info
    from sphwarp.kernels import momentum_energy

    wp.init()
    k = momentum_energy.pair_kernels("float32", art=True, hourglass=False, images=False).momentum_energy_list
    res = cubin_info.module_resources(k.module, 90)["momentum_energy_list"]
    assert res["registers"] <= 128 and res.get("frame_bytes", 0) == 0, res
    assert cubin_info.max_warps(res["registers"], 256) >= 16


def test_max_warps_per_multiprocessor():
    """benchmarks/cubin_info.py's occupancy bound: 65,536 registers per multiprocessor, allocated
    per warp in units of 256, whole blocks, at most 64 warps (H100): e.g. 165 registers (168 per
    thread, 5,376 per warp) leave room for one block of 8 warps, 64 registers for four."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import cubin_info

    assert [cubin_info.max_warps(r, 256) for r in (255, 165, 128, 102, 80, 64, 32)] == [8, 8, 16, 16, 24, 32, 64]
    assert cubin_info.max_warps(102, 128) == 16 and cubin_info.max_warps(102, 64) == 18
