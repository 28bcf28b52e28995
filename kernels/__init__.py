"""Device code: kernels/<workload>/<w>.cl, <w>.comp and <w>_warp.py. Installed as gpgpu/kernels/ (setup.py); loaded by file through gpgpu.backends.kernelsrc."""
