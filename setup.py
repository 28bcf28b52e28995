"""Packaging that pyproject.toml cannot say: the top-level kernels/ folder (device code) and the
matrix presets in benchmarks/presets/ are installed inside the gpgpu package, as gpgpu/kernels/ and
gpgpu/presets/, so an installed gpgpu finds them without the work tree and no generic top-level
`kernels` import name is installed. The top-level interop/ package (the hand-offs between APIs as
a library) is installed as `interop`. Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["gpgpu", "gpgpu.*", "interop", "interop.*"]) + ["gpgpu.kernels", "gpgpu.presets"],
    package_dir={"gpgpu.kernels": "kernels", "gpgpu.presets": "benchmarks/presets"},
    package_data={"gpgpu.kernels": ["*/*.cl", "*/*.comp", "*/*.py"], "gpgpu.presets": ["*.toml"]},
)
