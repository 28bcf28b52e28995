"""cloth on CuPy: benchmark_cloth_cupy.py's CpIntegrator itself (cloth/benchmark_scripts.py)."""

from gpgpu.workloads.cloth.benchmark_scripts import setup_cupy

IMPLEMENTATIONS = {"warp-example": setup_cupy}
