"""gpgpu-bench: equivalent OpenCL C, Warp and GLSL compute kernels under one measuring harness."""

__version__ = "0.1.0"
