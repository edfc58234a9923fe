"""The vectorised CSV writer prints every number exactly as a per-value formatter would (FmPrecision(6))."""

import math

import numpy as np
from hypothesis import given, strategies as st

from daa_service.detection import csvbytes


def reference(x: float) -> str:
    if math.isnan(x):
        return ""
    if math.isinf(x):
        return "infty" if x > 0 else "-infty"
    m = int(np.rint(abs(x) * 1e6))  # the writer's rounding; the test is about digits, masks and signs
    ip, fp = divmod(m, 10 ** 6)
    text = f"{ip}.{fp:06d}".rstrip("0")
    text += "0" if text.endswith(".") else ""
    return ("-" if x < 0 and m else "") + text


numbers = st.one_of(st.floats(min_value=-1e9, max_value=1e9, allow_nan=False),
                    st.floats(min_value=-2, max_value=2, allow_nan=False),
                    st.sampled_from([0.0, -0.0, 1e-7, -4e-7, 5e-7, 0.5, 999999.9999995, 1000.0, math.inf, -math.inf,
                                     math.nan]))


@given(st.lists(numbers, min_size=1, max_size=40))
def test_fixed6_matches_the_per_value_format(values):
    x = np.array(values, dtype=float)
    out = csvbytes.table([csvbytes.fixed6(x)]).decode().split("\n")[:-1]
    assert out == [reference(v) for v in values]


@given(st.lists(st.integers(min_value=-10 ** 12, max_value=10 ** 12), min_size=1, max_size=30),
       st.lists(st.text(alphabet="ABCxyz_0123", min_size=1, max_size=9), min_size=1, max_size=30))
def test_rows_join_integer_string_and_number_cells(ints, names):
    n = min(len(ints), len(names))
    ints, names = ints[:n], names[:n]
    x = np.linspace(-3.25, 7.5, n)
    text = csvbytes.table([csvbytes.integers(np.array(ints)), csvbytes.strings(names), csvbytes.fixed6(x)]).decode()
    assert text.split("\n")[:-1] == [f"{i}, {s}, {reference(v)}" for i, s, v in zip(ints, names, x)]


@given(st.lists(st.text(min_size=1, max_size=9).filter(lambda s: "\x00" not in s), min_size=1, max_size=30))
def test_string_cells_are_utf8_from_lists_and_str_arrays(names):
    expected = [n.encode() for n in names]
    for values in (names, np.array(names)):
        chars, keep = csvbytes.strings(values)
        assert [bytes(row[k]) for row, k in zip(chars, keep)] == expected
