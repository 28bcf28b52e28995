"""Why does NVIDIA's GL read 1 GiB slower than 512 MiB? A diagnostic for the GPU box.

On the H100 the GLSL vec4 reduce read 2.90 TB/s at 512 MiB and 2.24 TB/s at 1 GiB, in one buffer
or in two of 512 MiB with one dispatch each (reports/reference/h100-2026-12-25c), where OpenCL
read 1 GiB at 3.03. This script times one read shader (each invocation sums 16 vec4s, strided by
the grid, and writes one float) with the GL timer over the cases that tell the candidates apart:

  total      the same shader over 256, 512, 768 and 1024 MiB in one buffer (where it drops)
  split      1 GiB as 2 or 4 buffers, one dispatch each, with and without a glMemoryBarrier
             between them (is it the dispatches overlapping, both in flight over 1 GiB?)
  reread     one 512 MiB buffer read twice, two dispatches (as much data, half the memory)
  allocated  a 1 GiB buffer of which only the first 512 MiB is read (is it the allocation?)
  again      256 and 512 MiB once more, last (is it a state the large buffers left behind?)

    python benchmarks/gpu-box/gl_read_size.py [--dispatches 20] [--out FILE.json] [--only NAME]

--only runs the one case of that name in this process (run.sh's `gl-read-fresh` step runs each
single-buffer size so, a fresh process each: is 1 GiB slow on its own, or only after others?).

Runs on any GL 4.3 device (llvmpipe too, at a 16th of the sizes, where the figures only show the
script works); prints a table and writes the per-dispatch times as JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

import numpy as np

from gpgpu.backends import glsl

LOCAL_SIZE, ITEMS = 256, 16
MIB = 2**20
SHADER = f"""
#version 430
layout(local_size_x = {LOCAL_SIZE}) in;
layout(std430, binding = 0) readonly buffer Src {{ vec4 src[]; }};
layout(std430, binding = 1) writeonly buffer Dst {{ float partial[]; }};
uniform uint count4;   // vec4s this dispatch reads
uniform uint first;    // its first vec4 in the buffer
void main() {{
    uint stride = gl_NumWorkGroups.x * gl_NumWorkGroups.y * {LOCAL_SIZE}u;
    uint gid = gl_GlobalInvocationID.y * gl_NumWorkGroups.x * {LOCAL_SIZE}u + gl_GlobalInvocationID.x;
    vec4 acc = vec4(0.0);
    for (uint k = 0u; k < {ITEMS}u; ++k) {{
        uint i = gid + k * stride;
        if (i < count4) acc += src[first + i];
    }}
    partial[gid] = (acc.x + acc.y) + (acc.z + acc.w);
}}
"""


def cases(scale: int) -> list[dict]:
    """(name, buffer MiB each, buffers, reads: [(buffer, first MiB, MiB)], barrier between reads)."""
    s = lambda mib: mib // scale  # noqa: E731
    out = [dict(name=f"total {s(t)} MiB", sizes=[s(t)], reads=[(0, 0, s(t))], barrier=False)
           for t in (256, 512, 768, 1024)]
    for parts in (2, 4):
        for barrier in (False, True):
            each = s(1024) // parts
            out.append(dict(name=f"split {parts} x {each} MiB{' barrier' if barrier else ''}", sizes=[each] * parts,
                            reads=[(p, 0, each) for p in range(parts)], barrier=barrier))
    out.append(dict(name=f"reread 1 x {s(512)} MiB twice", sizes=[s(512)], reads=[(0, 0, s(512))] * 2,
                    barrier=True))
    out.append(dict(name=f"allocated {s(1024)}, read {s(512)} MiB", sizes=[s(1024)], reads=[(0, 0, s(512))],
                    barrier=False))
    # the first sizes again, last: a driver state the large buffers left (their memory kept after
    # release?) slows these too; a slowness of the size itself does not
    out += [dict(case, name=case["name"] + " again") for case in out[:2]]
    return out


def run_case(device, shader, case: dict, dispatches: int) -> dict:
    device.collect()
    buffers = []
    for mib in case["sizes"]:
        buffer = device.ctx.buffer(reserve=mib * MIB)
        buffer.write(np.ones(mib * MIB // 4, np.float32))
        buffers.append(buffer)
    grids = [device.grid(-(-mib * MIB // 16 // (LOCAL_SIZE * ITEMS))) for _, _, mib in case["reads"]]
    invocations = [gx * gy * LOCAL_SIZE for gx, gy in grids]
    partial = device.ctx.buffer(reserve=4 * max(invocations))

    def read_all() -> None:
        for index, ((which, first_mib, mib), (gx, gy)) in enumerate(zip(case["reads"], grids)):
            if index and case["barrier"]:
                device.barrier()
            shader["count4"], shader["first"] = mib * MIB // 16, first_mib * MIB // 16
            buffers[which].bind_to_storage_buffer(0)
            partial.bind_to_storage_buffer(1)
            shader.run(gx, gy, 1)

    times = [device.time(read_all) for _ in range(dispatches)]
    device.barrier()
    last = np.frombuffer(partial.read(), np.float32)[:invocations[-1]].astype(np.float64)
    ok = bool(last.sum() == case["reads"][-1][2] * MIB / 4)  # ones: the last read summed every float once
    for buffer in (*buffers, partial):
        buffer.release()
    moved = sum(mib for _, _, mib in case["reads"]) * MIB
    rest = times[len(times) // 2:]
    return {**case, "verified": ok, "times_s": times, "median_tbps": moved / statistics.median(rest) / 1e12}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dispatches", type=int, default=20, help="timed repeats per case (default 20)")
    parser.add_argument("--out", help="write the per-repeat times here as JSON")
    parser.add_argument("--only", help="run only the case of this name (as the table prints it)")
    args = parser.parse_args(argv)
    reason = glsl.availability()
    if reason:
        print(f"gl_read_size: GL unavailable: {reason}", file=sys.stderr)
        return 2
    devices = glsl.open_devices()
    device = next((d for d in devices if d.info.kind == "gpu"), devices[0])
    scale = 1 if device.info.kind == "gpu" else 16
    with device.ctx:
        shader = device.ctx.compute_shader(SHADER)
        chosen = [case for case in cases(scale) if args.only in (None, case["name"])]
        if not chosen:
            print(f"gl_read_size: no case named {args.only!r}; the cases: "
                  f"{', '.join(c['name'] for c in cases(scale))}", file=sys.stderr)
            return 2
        results = [run_case(device, shader, case, args.dispatches) for case in chosen]
    print(f"{device.info.slug}: a vec4 read shader ({ITEMS} vec4s per invocation, grid-strided), "
          f"{args.dispatches} repeats per case, timer {device.info.timer}")
    print(f"{'case':36} {'TB/s (median, 2nd half)':>24} verified")
    for r in results:
        print(f"{r['name']:36} {r['median_tbps']:24.3f} {r['verified']}")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"device": device.info.slug, "scale": scale, "cases": results}, f, indent=1)
    return 0 if all(r["verified"] for r in results) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
