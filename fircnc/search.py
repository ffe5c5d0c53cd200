"""Integer search by doubling, then bisection. No I/O."""

from __future__ import annotations

from typing import Callable, TypeVar

Value = TypeVar("Value")


def furthest(holds: Callable[[int], tuple[bool, Value]], limit: int, first: Value) -> tuple[int, Value]:
    """The furthest k in 1..``limit`` at which ``holds`` holds, and the value it gave there.

    k = 1 is taken to hold (with the value ``first``); the probes k = 2, 4, 8, ... (the last
    capped at ``limit``) go on while they hold, then bisection closes in between the last that
    held and the first that did not. For a predicate that holds up to some k and not after, that
    k; for another, some k that holds where k + 1 does not (or ``limit``), each probe checked
    whole. Where ``limit`` is 1 its one probe is k = 1, whose value is returned where it holds.
    """
    good, value, bad = 1, first, None
    span = 2
    while True:
        k = min(span, limit)
        held, found = holds(k)
        if not held:
            bad = k
            break
        good, value = k, found
        if k == limit:
            return good, value
        span *= 2
    while bad - good > 1:
        mid = (good + bad) // 2
        held, found = holds(mid)
        if held:
            good, value = mid, found
        else:
            bad = mid
    return good, value
