"""The reduce tolerance: exact where the math is exact, chain-bounded otherwise, never NaN."""

import math

import numpy as np
import pytest

from gpgpu.workloads import get
from gpgpu.workloads.spec import Cell

REDUCE = get("reduce")


def cell(op="sum", data="normal", n=2**12, variant="tree-local"):
    params = {"n": n, "op": op, "data": data, "host_memory": "copy"}
    return Cell("reduce", variant, "test:dev", tuple(params.items()))


def check(c, value, chain=None):
    rng = np.random.default_rng(3)
    inputs = REDUCE.make_inputs(c.p, rng)
    ref = REDUCE.reference(c.p, inputs)
    shape = {"serial_chain": chain} if chain is not None else None
    return REDUCE.check(c, inputs, ref, {"result": np.array([value(inputs, ref)], np.float32)}, shape), ref


def test_float32_pairwise_sum_passes_and_a_wrong_sum_fails():
    c = cell()
    ok, _ = check(c, lambda i, r: np.sum(i["x"]), chain=128)
    assert ok.ok
    bad, _ = check(c, lambda i, r: r["result"] + 1.0, chain=128)
    assert not bad.ok


def test_nan_never_passes():
    for op in ("sum", "min", "dot"):
        result, _ = check(cell(op), lambda i, r: np.nan)
        assert not result.ok


@pytest.mark.parametrize("op", ["min", "max"])
def test_min_max_are_bit_exact(op):
    c = cell(op)
    ok, ref = check(c, lambda i, r: r["result"])
    assert ok.ok and ok.detail == "bit-exact"
    off, _ = check(c, lambda i, r: np.nextafter(np.float32(r["result"]), np.float32(np.inf)))
    assert not off.ok


def test_integer_case_is_exact_in_any_order():
    c = cell("sum", "integer", n=2**16)
    inputs = REDUCE.make_inputs(c.p, np.random.default_rng(5))
    ref = REDUCE.reference(c.p, inputs)
    x = inputs["x"]
    orders = [np.cumsum(x, dtype=np.float32)[-1], np.cumsum(x[::-1], dtype=np.float32)[-1], np.sum(x)]
    assert all(float(v) == ref["result"] for v in orders)
    ok, _ = check(c, lambda i, r: np.float32(r["result"]))
    assert ok.ok
    one_off, _ = check(c, lambda i, r: np.float32(r["result"] + 1))
    assert not one_off.ok


def test_integer_case_refuses_sizes_that_cannot_be_exact():
    from gpgpu.errors import Skip

    with pytest.raises(Skip, match="2\\^24"):
        REDUCE.make_inputs(cell("sum", "integer", n=2**25).p, np.random.default_rng(0))


def test_tolerance_grows_with_the_serial_chain():
    c = cell()
    short, _ = check(c, lambda i, r: r["result"], chain=16)
    long, _ = check(c, lambda i, r: r["result"], chain=4096)
    assert long.tolerance > short.tolerance > 0
    assert math.isclose(long.tolerance / short.tolerance, (12 + 4096 + 2) / (12 + 16 + 2), rel_tol=0.01)


def test_compensated_bound_is_tight_and_a_plain_float32_sum_fails_it():
    """Cancelling data: float32 np.cumsum (a plain serial sum) is within the plain bound but not the
    compensated one; the exactly rounded sum passes both."""
    plain_cell, kahan_cell = cell(data="cancelling", n=2**14), cell(data="cancelling", n=2**14, variant="compensated")
    serial = lambda i, r: np.cumsum(i["x"], dtype=np.float32)[-1]  # noqa: E731
    exact = lambda i, r: np.float32(r["result"])  # noqa: E731
    plain, _ = check(plain_cell, serial, chain=2**14)
    assert plain.ok and plain.max_abs_err > 100
    loose, _ = check(kahan_cell, serial, chain=64)
    assert not loose.ok
    tight, ref = check(kahan_cell, exact, chain=64)
    assert tight.ok and tight.tolerance < 1e-3 * plain.tolerance


def test_cancelling_data_cancels():
    x = REDUCE.make_inputs({"n": 1000, "op": "sum", "data": "cancelling"}, np.random.default_rng(0))["x"]
    assert np.abs(x).max() > 1e7 and 0 < math.fsum(x) < 1000  # the big ones cancel, the small remain
