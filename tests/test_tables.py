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


def test_accuracy_table_lists_the_cancelling_cells_error_beside_bound():
    from gpgpu.readout.tables import accuracy_tables

    def checked(variant, data, err, bound):
        c = cell("opencl:x:y", variant, "strided", 1.0)
        c["params"] = {"n": 2**18, "op": "sum", "data": data, "local_size": 64}
        return {**c, "detail": {"check": {"ok": True, "max_abs_err": err, "rel_err": err / 6e4, "tolerance": bound}}}

    run = {"devices": {}, "cells": [checked("coarsened", "cancelling", 5.7e4, 2.5e7),
                                    checked("compensated", "cancelling", 2.16e-3, 3.6e3),
                                    checked("coarsened", "normal", 1e-3, 2.0)]}
    [text] = accuracy_tables(run)
    lines = text.splitlines()
    assert "data=cancelling" in lines[0]
    rows = [line for line in lines if line.startswith("opencl:x:y")]
    assert len(rows) == 2  # the normal-data cell is not an accuracy case
    assert "compensated" in rows[0] and "0.00216" in rows[0] and "3.6e+03" in rows[0]
    assert "coarsened" in rows[1] and "5.7e+04" in rows[1]
    assert accuracy_tables({"devices": {}, "cells": [checked("coarsened", "normal", 1e-3, 2.0)]}) == []
