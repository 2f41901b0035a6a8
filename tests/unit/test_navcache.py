"""The on-disk navigation cache (commflock.agents.geometry.navigation_cache): exact, memory-mapped, atomic."""

from __future__ import annotations

import mmap
from pathlib import Path

import numpy as np
import pytest

from commflock.agents.flocking import kernels
from commflock.agents.geometry import navigation_cache as navcache
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.waypoint import open_field_inputs, open_field_step
from commflock.agents.geometry.navigation import NavigationFunction, cache_key
from common import GOAL, OBSTACLES, XI, BOUNDS, assert_same, entry_of, load
from common import built  # noqa: F401  (a fixture)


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
    assert np.isinf(built.cache_arrays()["cell_vals"]).any()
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
    for name, arr in nav.cache_arrays().items():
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
    want = open_field_step(q, nbrs, built, params, BOUNDS, None)  # the one-call kernel, not the general path
    built(pts)
    counts = (len(kernels.open_step.signatures), len(kernels.nf_points.signatures))
    got = open_field_step(q, nbrs, mapped, params, BOUNDS, None)
    mapped(pts)
    assert (len(kernels.open_step.signatures), len(kernels.nf_points.signatures)) == counts
    assert want is not None and got is not None and not got.stayed
    assert np.array_equal(got.waypoint, want.waypoint)
    usable, cells = open_field_inputs(params, mapped)[4], open_field_inputs(params, mapped)[6]
    assert type(usable) is np.ndarray and np.shares_memory(usable, mapped.cell_ok)  # no copy
    assert cells is mapped.cache_arrays()["cell_vals"]


def test_a_warm_entry_is_loaded_not_rebuilt(built, tmp_path, counted_builds):
    first = load(tmp_path)
    assert len(counted_builds) == 1
    a, b = load(tmp_path), load(tmp_path)
    assert len(counted_builds) == 1
    assert_same(a, b)
    assert_same(a, first)
    assert not np.shares_memory(a.values, b.values)  # two mappings of the same file


def test_a_given_build_makes_the_entry_on_a_miss_only(built, tmp_path, counted_builds):
    made: list[int] = []

    def build() -> NavigationFunction:
        made.append(1)
        return built

    first = navcache.cached_navigation(OBSTACLES, BOUNDS, GOAL, XI, tmp_path, build=build)
    again = navcache.cached_navigation(OBSTACLES, BOUNDS, GOAL, XI, tmp_path, build=build)
    assert (len(made), len(counted_builds)) == (1, 0)
    assert_same(first, built)
    assert_same(again, built)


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
