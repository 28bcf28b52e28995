"""Commands behind the CLI's subcommands that are more than a harness call: verify, blur a real
image, export, import pytest-benchmark results. Layer: commands -> readout -> harness ->
workloads -> backends -> kernels; nothing here is imported by a lower layer."""
