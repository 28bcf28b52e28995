import math

import numpy as np
import pytest

from gpgpu.errors import BadInput, GpgpuError
from gpgpu.harness.stats import Stats
from gpgpu.workloads.axes import Axis, format_state, parse_set_option

N = Axis("n", "pow2", (1024,), minimum=2**10, maximum=2**28)
LS = Axis("local_size", "int", (256,), minimum=1, maximum=1024)
OP = Axis("op", "str", ("sum",), choices=("sum", "min"))


def test_pow2_axis_parses_and_prints_powers_of_two():
    assert N.parse("2^20") == 2**20
    assert N.parse(4096) == 4096
    assert format_state({"n": N, "local_size": LS}, {"n": 2**20, "local_size": 96}) == "n=2^20 local_size=96"


@pytest.mark.parametrize("raw", ["3000", "2^9", "2^29", "abc", True])
def test_bad_pow2_values_are_rejected(raw):
    with pytest.raises(GpgpuError):
        N.parse(raw)


def test_int_axis_allows_non_powers_of_two_within_range():
    assert LS.parse("96") == 96
    with pytest.raises(GpgpuError, match="1..1024"):
        LS.parse("2048")


def test_string_axis_names_valid_choices():
    with pytest.raises(BadInput, match="sum, min"):
        OP.parse("mean")


def test_set_option_parsing():
    assert parse_set_option("n=2^10,2^12") == ("n", ["2^10", "2^12"])
    for bad in ("n", "=1", "n="):
        with pytest.raises(GpgpuError):
            parse_set_option(bad)


def test_stats_fields():
    s = Stats.from_samples([1.0, 2.0, 3.0, 4.0, 100.0])
    assert s.n == 5 and s.median == 3.0 and s.min == 1.0 and s.max == 100.0
    assert s.q25 == 2.0 and s.q75 == 4.0 and s.iqr == 2.0
    assert math.isclose(s.rel_noise, 2.0 / 3.0)
    assert 0 < s.median_rel_error < s.rel_noise
    assert set(s.as_dict()) >= {"median", "min", "iqr", "rel_noise"}


def test_stats_median_error_shrinks_with_more_samples():
    rng = np.random.default_rng(0)
    few = Stats.from_samples(1 + 0.01 * rng.standard_normal(10))
    many = Stats.from_samples(1 + 0.01 * rng.standard_normal(1000))
    assert many.median_rel_error < few.median_rel_error


def test_stats_needs_samples():
    with pytest.raises(ValueError):
        Stats.from_samples([])
