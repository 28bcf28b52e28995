from gpgpu.readout.tables import cells_table, contrast_table


def cell(device, variant, access, gbps, n=2**20):
    return {"workload": "reduce", "variant": variant, "device": device, "status": "verified",
            "reason": "", "params": {"n": n, "op": "sum", "access": access, "local_size": 64},
            "gbps": gbps, "traffic_kind": "read", "median_s": 1e-3, "e2e_median_s": None}


def test_flip_table_names_each_device_winner_and_the_other_access_pattern():
    run = {"devices": {}, "cells": [
        cell("opencl:pocl:cpu", "private", "contiguous", 20.0), cell("opencl:pocl:cpu", "vec4", "strided", 5.0),
        cell("opencl:nvidia:h100", "vec4", "strided", 3000.0),
        cell("opencl:nvidia:h100", "private", "contiguous", 600.0),
        cell("opencl:nvidia:h100", "vec4", "strided", 9999.0, n=2**10),  # only the largest n counts
    ]}
    text = contrast_table(run, "reduce", "access", {"op": "sum"})
    cpu = next(line for line in text.splitlines() if line.startswith("opencl:pocl:cpu"))
    gpu = next(line for line in text.splitlines() if line.startswith("opencl:nvidia:h100"))
    assert "private contiguous" in cpu and "vec4 strided" in cpu and "25% of winner" in cpu
    assert gpu.index("vec4 strided") < gpu.index("private contiguous") and "20% of winner" in gpu
    assert "9999" not in text


def test_cells_table_shows_failures_with_reasons():
    failed = {**cell("glsl:x:y", "atomic", "strided", None), "status": "failed",
              "reason": "verification failed before timing: got nan"}
    text = cells_table({"devices": {}, "cells": [failed]})
    assert "failed: verification failed before timing: got nan" in text


def test_blur_pivot_is_variant_by_radius_per_device():
    from gpgpu.readout.tables import pivot_tables

    def blur(variant, radius, gbps, group="16x16"):
        return {"workload": "blur", "variant": variant, "device": "opencl:x:y", "status": "verified",
                "reason": "", "params": {"size": 256, "radius": radius, "group": group}, "gbps": gbps,
                "traffic_kind": "copy"}

    run = {"devices": {}, "cells": [blur("separable-local", 8, 2.0), blur("separable-local", 8, 3.0, "32x8"),
                                    blur("direct-2d", 1, 1.5), blur("separable-local", 1, 4.0)]}
    text = pivot_tables(run, "blur", "variant", "radius")
    assert "opencl:x:y: blur GB/s" in text and "radius=1" in text and "radius=8" in text
    local = next(line for line in text.splitlines() if line.startswith("separable-local"))
    assert local.split()[1:] == ["4", "3"]  # the best group wins each column
