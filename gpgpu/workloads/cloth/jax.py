"""cloth on jax: benchmark_cloth_jax.py's JxIntegrator itself (cloth/benchmark_scripts.py)."""

from gpgpu.workloads.cloth.benchmark_scripts import setup_jax

IMPLEMENTATIONS = {"warp-example": setup_jax}
