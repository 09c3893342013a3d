"""A bounded memo: the values of the last few keys, for work that repeats within one run."""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TypeVar

Value = TypeVar("Value")


def remembered(store: dict, key: Hashable, compute: Callable[[], Value], size: int) -> Value:
    """``store[key]``, computed by ``compute()`` when missing; the oldest keys go beyond ``size`` entries.

    ``compute`` must be deterministic given ``key``: a result then never depends on what the
    store held before.
    """
    if key not in store:
        value = compute()
        while len(store) >= size:
            del store[next(iter(store))]
        store[key] = value
    return store[key]
