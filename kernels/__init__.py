"""Warp device code of sphwarp (installed as ``sphwarp.kernels``).

Importing this package sets the Warp options every sphwarp module is built with: no adjoint
(backward) code, which halves compile times, and a quiet log.
"""

import warp as wp

wp.config.enable_backward = False
wp.config.log_level = wp.LOG_WARNING
