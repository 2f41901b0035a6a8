"""The on-disk navigation cache (commflock.agents.geometry.navigation_cache): exact, memory-mapped, atomic."""

from __future__ import annotations

import mmap
import multiprocessing
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from commflock.agents.flocking import kernels
from commflock.agents.geometry import navigation_cache as navcache
from commflock.agents.flocking.step import FlockingParams, _open_step, _open_step_inputs
from commflock.agents.geometry.navigation import NavigationFunction, cache_key

BOUNDS = (0.0, 0.0, 12.0, 10.0)
GOAL = (10.0, 1.0)
XI = 0.25
# A wall, a U open away from the goal and a closed ring whose inside is unreachable: inf
# node values and unusable cells of both kinds (touching an obstacle, unreachable).
RING = Polygon([(9, 5), (11.5, 5), (11.5, 9), (9, 9)], [[(9.5, 5.5), (11, 5.5), (11, 8.5), (9.5, 8.5)]])
OBSTACLES = [box(2.0, 3.0, 3.0, 9.5), Polygon([(6, 2), (9, 2), (9, 6), (8, 6), (8, 3), (7, 3), (7, 6), (6, 6)]), RING]
FIELDS = ("values", "cell_ok", "_cell_vals", "origin", "goal", "requested_goal")


@pytest.fixture(scope="module")
def built() -> NavigationFunction:
    return NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, XI)


def load(folder: Path) -> NavigationFunction:
    return navcache.cached_navigation(OBSTACLES, BOUNDS, GOAL, XI, folder)


def entry_of(folder: Path) -> Path:
    return folder / f"{cache_key(OBSTACLES, BOUNDS, GOAL, XI)}{navcache.ENTRY_SUFFIX}"


def assert_same(a: NavigationFunction, b: NavigationFunction) -> None:
    """Equal bit for bit: every array (inf where the other has inf) and ξ."""
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y), name
    assert a.xi == b.xi


def is_mapped(arr: np.ndarray) -> bool:
    """Whether the array's memory is an mmap (following the ``base`` chain)."""
    base = arr
    while base is not None:
        if isinstance(base, mmap.mmap):
            return True
        base = getattr(base, "base", None)
    return False


@pytest.fixture()
def counted_builds(monkeypatch) -> list[int]:
    """Counts calls of NavigationFunction.build."""
    calls: list[int] = []
    real = NavigationFunction.build.__func__

    def build(cls, *args, **kwargs):
        calls.append(1)
        return real(cls, *args, **kwargs)

    monkeypatch.setattr(NavigationFunction, "build", classmethod(build))
    return calls


def test_the_cached_function_is_the_built_one_bit_for_bit(built, tmp_path):
    assert np.isinf(built.values).any() and not built.cell_ok.all()
    assert np.isinf(built._cell_vals).any()
    first, again = load(tmp_path), load(tmp_path)  # the writer's return and a reader's
    pts = np.random.default_rng(3).uniform([-1, -1], [13, 11], (3000, 2))
    for nav in (first, again):
        assert_same(nav, built)
        assert np.array_equal(nav(pts), built(pts))
        assert nav.value(7.5, 4.0) == built.value(7.5, 4.0)
        assert nav.usable_within(0.5, 0.5, 1.5, 1.5) and not nav.usable_within(1.5, 3.5, 3.5, 4.5)
        assert nav.blocked_region().equals(built.blocked_region())
        assert nav.grid()[:5] == built.grid()[:5]


def test_loaded_arrays_are_writeable_plain_views_of_the_file(tmp_path):
    load(tmp_path)
    nav = navcache.read_entry(entry_of(tmp_path))
    for name in ("values", "cell_ok", "_cell_vals"):
        arr = getattr(nav, name)
        assert type(arr) is np.ndarray, name  # not np.memmap: numba sees a plain array
        assert arr.flags.writeable and arr.flags.c_contiguous and arr.flags.aligned, name
        assert is_mapped(arr), name  # pages of the file, not a private copy
    # Copy-on-write: a write stays in this process's array, not in the file.
    want = float(nav.values[0, 0])
    nav.values[0, 0] = -1.0
    assert navcache.read_entry(entry_of(tmp_path)).values[0, 0] == want


def test_the_kernels_see_the_same_array_types_as_for_a_built_function(built, tmp_path):
    mapped = load(tmp_path)
    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.1, margin=0.05)
    q, nbrs = np.array([1.2, 1.2]), np.array([[0.4, 1.2], [1.2, 2.0], [2.0, 0.7]])
    pts = np.array([[1.0, 1.0], [7.5, 4.0]])
    want = _open_step(q, nbrs, built, params, BOUNDS, None)  # the one-call kernel, not the general path
    built(pts)
    counts = (len(kernels.open_step.signatures), len(kernels.nf_points.signatures))
    got = _open_step(q, nbrs, mapped, params, BOUNDS, None)
    mapped(pts)
    assert (len(kernels.open_step.signatures), len(kernels.nf_points.signatures)) == counts
    assert want is not None and got is not None and not got.stayed
    assert np.array_equal(got.waypoint, want.waypoint)
    usable, cells = _open_step_inputs(params, mapped)[4], _open_step_inputs(params, mapped)[6]
    assert type(usable) is np.ndarray and np.shares_memory(usable, mapped.cell_ok)  # no copy
    assert cells is mapped._cell_vals


def test_a_warm_entry_is_loaded_not_rebuilt(built, tmp_path, counted_builds):
    first = load(tmp_path)
    assert len(counted_builds) == 1
    a, b = load(tmp_path), load(tmp_path)
    assert len(counted_builds) == 1
    assert_same(a, b)
    assert_same(a, first)
    assert not np.shares_memory(a.values, b.values)  # two mappings of the same file


def _truncate(path: Path, keep: int) -> None:
    path.write_bytes(path.read_bytes()[:keep])


DAMAGES = {
    "missing values": lambda e: (e / "values.npy").unlink(),
    "missing meta": lambda e: (e / "meta.json").unlink(),
    "truncated data": lambda e: _truncate(e / "cell_vals.npy", (e / "cell_vals.npy").stat().st_size - 8),
    "truncated header": lambda e: _truncate(e / "values.npy", 40),
    "empty file": lambda e: _truncate(e / "cell_ok.npy", 0),
    "bad meta": lambda e: (e / "meta.json").write_text("{\"format\": "),
    "other format": lambda e: (e / "meta.json").write_text((e / "meta.json").read_text().replace("-v1", "-v0")),
    "wrong shape": lambda e: np.save(e / "cell_ok.npy", np.ones((3, 3), dtype=bool)),
    "wrong dtype": lambda e: np.save(e / "values.npy", np.load(e / "values.npy").astype(np.float32)),
}


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_a_damaged_entry_is_rebuilt(built, tmp_path, counted_builds, damage):
    load(tmp_path)
    DAMAGES[damage](entry_of(tmp_path))
    with pytest.raises((OSError, ValueError, KeyError, EOFError)):
        navcache.read_entry(entry_of(tmp_path))
    assert_same(load(tmp_path), built)
    assert len(counted_builds) == 2
    assert_same(navcache.read_entry(entry_of(tmp_path)), built)  # stored whole again
    assert [p.name for p in tmp_path.iterdir()] == [entry_of(tmp_path).name]  # no leftovers


def test_a_file_in_place_of_the_entry_is_replaced(built, tmp_path):
    entry_of(tmp_path).write_bytes(b"not a directory")
    assert_same(load(tmp_path), built)
    assert entry_of(tmp_path).is_dir()


def test_old_npz_files_are_ignored_and_kept(built, tmp_path):
    old = tmp_path / f"{cache_key(OBSTACLES, BOUNDS, GOAL, XI)}.npz"
    old.write_bytes(b"an old cache file")
    assert_same(load(tmp_path), built)
    assert old.read_bytes() == b"an old cache file"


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
    ctx = multiprocessing.get_context("fork")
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
