"""The navigation cache under concurrent writers: processes race to store one entry."""

from __future__ import annotations

import multiprocessing
from pathlib import Path

import numpy as np
import pytest

from commflock.agents.geometry import navigation_cache as navcache
from commflock.agents.geometry.navigation import NavigationFunction

from common import FIELDS, GOAL, OBSTACLES, XI, BOUNDS, assert_same, entry_of
from common import built  # noqa: F401  (a fixture)


def _race(barrier, folder: str, queue, store_only: bool) -> None:
    """A writer process: built before the barrier, then all store at once."""
    nav = NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, XI)
    barrier.wait()
    if store_only:
        queue.put(navcache.write_entry(nav, entry_of(Path(folder))))
    else:
        got = navcache.cached_navigation(OBSTACLES, BOUNDS, GOAL, XI, folder)
        queue.put(all(np.array_equal(getattr(got, n), getattr(nav, n)) for n in FIELDS))


@pytest.mark.parametrize("store_only", [True, False])
def test_concurrent_writers_leave_one_valid_entry(built, tmp_path, store_only):
    # a fresh server forks the writers: forked from this process, a writer would inherit the
    # locks of the threads the runs before it left here (zenoh's) in whatever state, and can hang on one
    ctx = multiprocessing.get_context("forkserver")
    n = 4
    barrier, queue = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_race, args=(barrier, str(tmp_path), queue, store_only)) for _ in range(n)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=120) for _ in procs]
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    if store_only:
        assert sorted(results) == [False] * (n - 1) + [True]  # one rename won
    else:
        assert all(results)
    assert [p.name for p in tmp_path.iterdir()] == [entry_of(tmp_path).name]
    assert_same(navcache.read_entry(entry_of(tmp_path)), built)
