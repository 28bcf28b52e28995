"""scan peer baseline on CUDA: cupy.cumsum (CUB's device scan), made exclusive."""

from __future__ import annotations

from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp = device.cupy
    with cp.cuda.Device(device.index):
        x = cp.asarray(inputs["x"])
        out = cp.empty_like(x)

    def run():
        with cp.cuda.Device(device.index):
            out[0] = 0
            cp.cumsum(x[:-1], dtype=x.dtype, out=out[1:])

    def end_to_end():
        with cp.cuda.Device(device.index):
            fresh, result = cp.asarray(inputs["x"]), cp.empty_like(x)
            result[0] = 0
            cp.cumsum(fresh[:-1], dtype=x.dtype, out=result[1:])
            cp.asnumpy(result)

    return Launch(run=run, outputs=lambda: {"out": cp.asnumpy(out)}, end_to_end=end_to_end,
                  launch_shape={"call": "cupy.cumsum(x[:-1], out=out[1:]) (CUB)"},
                  check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
