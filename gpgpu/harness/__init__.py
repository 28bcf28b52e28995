"""The harness: matrix files and their expansion, how one cell is measured, the worker processes,
the runner that drives them, the results database and its statistics. It knows workloads only
through their specs (gpgpu.workloads) and devices only through the backend contract."""
