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
