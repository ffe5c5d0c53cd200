"""fircnc.search.furthest against a brute-force scan."""

import math

from hypothesis import given
from hypothesis import strategies as st

from fircnc.search import furthest


@given(st.integers(1, 5000), st.data())
def test_furthest_finds_the_last_k_of_a_monotone_predicate_in_few_probes(limit, data):
    """Holding up to t and not after: t (the brute-force scan's answer) and the value given
    there, in at most 2 log2(limit) + 2 probes; k = 1 is taken to hold, not probed, unless it is
    the limit."""
    threshold = data.draw(st.integers(1, limit))
    probes = []

    def holds(k):
        probes.append(k)
        return k <= threshold, -k

    k, value = furthest(holds, limit, "first")
    brute = max(j for j in range(1, limit + 1) if j <= threshold)
    assert k == brute
    assert value == ("first" if k == 1 and limit > 1 else -k)
    assert all(1 < p <= limit for p in probes) or probes == [1] == [limit]
    assert len(probes) <= 2 * math.log2(limit) + 2


@given(st.integers(1, 300), st.lists(st.booleans(), min_size=300, max_size=300))
def test_furthest_of_any_predicate_holds_where_the_next_fails(limit, table):
    """For a predicate that is not monotone: a k that holds (or 1) where k + 1 fails (or k is
    the limit)."""
    k, _ = furthest(lambda j: (table[j - 1], None), limit, None)
    assert 1 <= k <= limit
    assert k == 1 or table[k - 1]
    assert k == limit or not table[k]
