"""``distinct`` (the hypotheses kept before the final fits) against its dense reference; growing's row sums."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from geomfit.image.detect.passes import distinct, distinct_dense


def _case(seed: int, h: int, a: int, per: int, integer: bool):
    rng = np.random.default_rng(seed)
    m = np.zeros((h, a), dtype=bool)
    for i in range(h):
        m[i, rng.choice(a, size=min(a, int(rng.integers(0, per + 1))), replace=False)] = True
    if h > 1:  # copies and subsets of other rows
        m[rng.integers(0, h, size=h // 3)] = m[rng.integers(0, h, size=h // 3)]
        sub = rng.integers(0, h, size=h // 3)
        m[sub] &= rng.random((sub.size, a)) < 0.5
    alen = rng.integers(1, 6, size=a).astype(float) if integer else rng.random(a) * 50 + 1e-3
    return m, alen


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(0, 40), st.integers(1, 30), st.integers(0, 6), st.booleans())
def test_distinct_matches_dense(seed, h, a, per, integer):
    m, alen = _case(seed, h, a, per, integer)
    np.testing.assert_array_equal(distinct(m, alen), distinct_dense(m, alen))


def test_distinct_examples():
    m = np.array([[1, 1, 0, 0], [1, 0, 0, 0], [1, 1, 0, 0], [0, 0, 1, 1], [0, 0, 0, 0]], dtype=bool)
    alen = np.array([2.0, 3.0, 1.0, 1.0])
    # row 1 lies in row 0, row 2 copies row 0, the empty row lies in every row
    assert distinct(m, alen).tolist() == [0, 3]
    assert distinct(np.zeros((0, 4), dtype=bool), alen).size == 0
    assert distinct(np.ones((3, 4), dtype=bool), alen).tolist() == [0]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.lists(st.integers(0, 20), max_size=30), st.booleans())
def test_row_sums_bitwise(seed, counts, integer):
    from geomfit.image.detect.hypotheses import row_sums

    rng = np.random.default_rng(seed)
    counts = np.array(counts, dtype=np.int64)
    n = int(counts.sum())
    values = rng.integers(0, 1000, size=n) if integer else rng.random(n) * 10.0 ** rng.integers(-3, 4, size=n)
    got = row_sums(values, counts)
    ends = np.cumsum(counts)
    want = [values[e - c:e].sum() for c, e in zip(counts, ends)]
    assert got.dtype == values.dtype
    np.testing.assert_array_equal(got, np.array(want, dtype=values.dtype))
