"""sphwarp: Smoothed Particle Hydrodynamics for impacts and fracture in solids, on NVIDIA Warp."""

__version__ = "0.1.0"
