"""Where does NVIDIA's GL driver keep a compute shader's buffers? A diagnostic for the GPU box.

On the H100 (reports/reference/h100-2026-12-21-bars) GLSL blur ran 3.4-11 ms at 8192^2 where
OpenCL took 0.54, and the first GLSL cell of a fresh input was 6x slower than the next: what a
buffer in host memory, read over PCIe, would do. The GL ceilings, whose buffers are reused across
cells, reached 2.85 TB/s. This script times one copy shader (dst = src * 1.5, 256 MiB each way)
over buffers made and used each way the harness does, with the GL timer, dispatch by dispatch:

  mutable    glBufferData (moderngl's ctx.buffer), the harness's device.empty / HostInput
  immutable  glBufferStorage with GL_DYNAMIC_STORAGE_BIT only (no mapping, no client storage)

each (a) uploaded once, (b) re-uploaded with glBufferSubData before every dispatch (the
end-to-end loop), (c) its output mapped for reading after every dispatch (moderngl's read_into:
glMapBufferRange(GL_MAP_READ_BIT), how the harness read results before its staging copy; mutable
only, an immutable store without GL_MAP_READ_BIT cannot be mapped), (d) its output copied to a
staging buffer and that one read after every dispatch (the harness's download now). A case near
the copy ceiling lives in video memory; one near 50 GB/s (PCIe 5 x16, one way) does not.

    python benchmarks/gpu-box/gl_residency.py [--mib 256] [--dispatches 40] [--out FILE.json]

Runs on any GL 4.4 device (llvmpipe too, where every case is host memory and the figures only
show the script works); prints a table and writes the per-dispatch times as JSON.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import statistics
import sys
import weakref

import numpy as np

from gpgpu.backends import glsl

GL_DYNAMIC_STORAGE_BIT = 0x0100
CASES = [("mutable", "once"), ("mutable", "reupload"), ("mutable", "map-read"), ("mutable", "staged-read"),
         ("immutable", "once"), ("immutable", "reupload"), ("immutable", "staged-read")]
LOCAL_SIZE = 256
SHADER = f"""
#version 430
layout(local_size_x = {LOCAL_SIZE}) in;
layout(std430, binding = 0) readonly buffer Src {{ float src[]; }};
layout(std430, binding = 1) writeonly buffer Dst {{ float dst[]; }};
uniform uint count;
void main() {{
    uint i = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * {LOCAL_SIZE}u + gl_GlobalInvocationID.x;
    if (i < count) dst[i] = src[i] * 1.5;
}}
"""


def immutable_buffer(device, nbytes: int):
    """glBufferStorage(GL_DYNAMIC_STORAGE_BIT): glBufferSubData allowed, no mapping, no client
    storage hint; wrapped as a moderngl external buffer and deleted with its wrapper."""
    gl = device.gl
    name = ctypes.c_uint(0)
    gl.glGenBuffers(1, ctypes.byref(name))
    gl.glBindBuffer(glsl.GL_COPY_WRITE_BUFFER, name.value)
    gl.glBufferStorage(glsl.GL_COPY_WRITE_BUFFER, nbytes, None, GL_DYNAMIC_STORAGE_BIT)
    gl.glBindBuffer(glsl.GL_COPY_WRITE_BUFFER, 0)
    device.check_error("glBufferStorage(GL_DYNAMIC_STORAGE_BIT)")
    buffer = device.ctx.external_buffer(name.value, nbytes)
    weakref.finalize(buffer, device.delete_buffer, name.value)
    return buffer


def make_buffer(device, kind: str, nbytes: int):
    device.collect()
    if kind == "mutable":
        return device.ctx.buffer(reserve=nbytes)
    return immutable_buffer(device, nbytes)


def staged_read(device, staging, buffer, out: np.ndarray) -> None:
    device.ctx.copy_buffer(staging, buffer, size=out.nbytes)
    staging.read_into(out)


def run_case(device, shader, kind: str, use: str, host: np.ndarray, dispatches: int) -> dict:
    nbytes = host.nbytes
    src, dst = make_buffer(device, kind, nbytes), make_buffer(device, kind, nbytes)
    staging = device.ctx.buffer(reserve=nbytes, dynamic=True)
    src.write(host)
    readback = np.empty_like(host)
    groups = -(-host.size // LOCAL_SIZE)
    gx, gy = device.grid(groups)
    shader["count"] = host.size

    def dispatch() -> None:
        src.bind_to_storage_buffer(0)
        dst.bind_to_storage_buffer(1)
        shader.run(gx, gy, 1)

    times = []
    for _ in range(dispatches):
        if use == "reupload":
            src.write(host)
        times.append(device.time(dispatch))
        if use == "map-read":
            dst.read_into(readback)
        elif use == "staged-read":
            staged_read(device, staging, dst, readback)
    staged_read(device, staging, dst, readback)
    ok = bool(np.array_equal(readback, host * np.float32(1.5)))
    for buffer in (src, dst, staging):
        buffer.release()
    moved = 2 * nbytes  # read src, write dst
    rest = times[len(times) // 2:]
    return {"kind": kind, "use": use, "verified": ok, "times_s": times,
            "first_gbps": moved / times[0] / 1e9, "median_gbps": moved / statistics.median(rest) / 1e9}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mib", type=int, default=256, help="MiB per buffer (default 256)")
    parser.add_argument("--dispatches", type=int, default=40, help="timed dispatches per case (default 40)")
    parser.add_argument("--out", help="write the per-dispatch times here as JSON")
    args = parser.parse_args(argv)
    reason = glsl.availability()
    if reason:
        print(f"gl_residency: GL unavailable: {reason}", file=sys.stderr)
        return 2
    devices = glsl.open_devices()
    device = next((d for d in devices if d.info.kind == "gpu"), devices[0])
    host = np.random.default_rng(1).random(args.mib * 2**20 // 4, dtype=np.float32)
    with device.ctx:
        shader = device.ctx.compute_shader(SHADER)
        cases = [run_case(device, shader, kind, use, host, args.dispatches) for kind, use in CASES]
    print(f"{device.info.slug}: copy shader over {args.mib} MiB each way, {args.dispatches} dispatches, "
          f"timer {device.info.timer}")
    print(f"{'buffers':10} {'use':12} {'first GB/s':>11} {'median GB/s (2nd half)':>23} verified")
    for c in cases:
        print(f"{c['kind']:10} {c['use']:12} {c['first_gbps']:11.1f} {c['median_gbps']:23.1f} {c['verified']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"device": device.info.slug, "mib": args.mib, "cases": cases}, f, indent=1)
    return 0 if all(c["verified"] for c in cases) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
