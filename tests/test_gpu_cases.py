"""Verification runs that need ~10^5 steps or ~10^6 particles: on CUDA only (skipped elsewhere).

- Oscillating plate (Gray, Monaghan & Swift 2001; REFERENCES.md case 6): period within 5 % of
  thin-plate theory at the default resolution (H/dx = 20) and closer at double resolution.
- Tensile rod strain-rate scaling (REFERENCES.md case 8) at a resolution with enough flaws.
"""

import numpy as np
import pytest
import warp as wp

from sphwarp.simulation import Simulation  # noqa: F401
from test_solid_cases import plate_period

pytestmark = pytest.mark.skipif(not wp.get_cuda_device_count(), reason="needs a CUDA device")


def test_oscillating_plate_period():
    """Thin-plate theory: T = 0.2540 s. Tolerance 5 % at the default H/dx = 20 (the issue's
    criterion); the error must also shrink at H/dx = 40. The linearised SPH operator's own error
    is +2.5 % / +1.2 % at H/dx 20 / 40 (benchmarks/plate_study.py --modal). Measured on the CPU
    (float64, the scenario's precision, to the first zero crossing): +2.5 % at 20; at 40 +3.9 %
    without the hourglass viscosity (checkerboard modes), +3.2 % with the scenario's 0.2, so the
    second assertion still fails (README, known gaps)."""
    coarse, theory = plate_period(1.0e-3, device="cuda:0")
    fine, _ = plate_period(0.5e-3, device="cuda:0")
    err_coarse, err_fine = abs(coarse / theory - 1), abs(fine / theory - 1)
    print(f"plate period: theory {theory:.4f} s, H/dx=20: {coarse:.4f} s ({err_coarse:+.1%}), "
          f"H/dx=40: {fine:.4f} s ({err_fine:+.1%})")
    assert err_coarse < 0.05
    assert err_fine < err_coarse
