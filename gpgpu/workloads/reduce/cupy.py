"""reduce peer baseline: cupy.sum / min / max / dot (CUB device reductions)."""

from __future__ import annotations

from gpgpu.workloads.reduce.host import as_result
from gpgpu.workloads.spec import Cell, Launch


def setup(cell: Cell, device, inputs: dict) -> Launch:
    cp, op = device.cupy, cell.p["op"]
    with cp.cuda.Device(device.index):
        x = cp.asarray(inputs["x"])
        y = cp.asarray(inputs["y"]) if op == "dot" else None
        out = cp.full(1, float("nan"), dtype=cp.float32)
    calls = {"sum": cp.sum, "min": cp.min, "max": cp.max}

    def run():
        with cp.cuda.Device(device.index):
            value = cp.dot(x, y) if op == "dot" else calls[op](x)
            out[...] = value

    def end_to_end():
        with cp.cuda.Device(device.index):
            fresh = cp.asarray(inputs["x"])
            value = cp.dot(fresh, cp.asarray(inputs["y"])) if op == "dot" else calls[op](fresh)
            as_result(cp.asnumpy(value))

    return Launch(run=run, outputs=lambda: as_result(cp.asnumpy(out)), end_to_end=end_to_end,
                  launch_shape={"call": f"cupy.{op}"}, check_context={"serial_chain": cell.p["n"]})


IMPLEMENTATIONS = {"library": setup}
