"""The kernels' first compile: in two helpers, the importer loading every kernel from the cache.

Each case imports the kernels in a fresh interpreter over an empty numba cache, as the
fork server does the first time after an install.
"""

import json
import os
import subprocess
import sys

import pytest

# In the child: import the kernels (which warms them up), then report numba's cache
# statistics per public kernel and one step's result, every float as its hex digits.
PROBE = r"""
import json, os, sys
if sys.argv[1] == "one-core":
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
import numpy as np
from commflock.agents.flocking import kernels as k

rng = np.random.default_rng(5)
q = np.array([0.2, -0.1])
nbrs = q + rng.uniform(-0.8, 0.8, (6, 2))
cells = rng.uniform(0.0, 3.0, (40 * 40, 4))
usable = np.ones((40, 40), dtype=np.bool_)
consts = np.array([1.0, 1.0, 0.1, np.cos(np.pi / 8), 0.2, 1.0, 0.3, 0.01, 0.0, 0.03, -5.0, -5.0, 0.25])
out = k.open_step(q, nbrs, np.array([-4.0, -4.0, 4.0, 4.0]), k._UNIT, k._GAUSS, k._GAUSS, k._GAUSS, usable,
                  np.array([-5.0, -5.0, 5.0, 5.0]), cells, 41, 41, consts)
flat = []
for item in out:
    flat.extend(float(v).hex() for v in np.ravel(item))
print(json.dumps({
    "hits": {f.__name__: sum(f.stats.cache_hits.values()) for f in k._PUBLIC},
    "misses": {f.__name__: sum(f.stats.cache_misses.values()) for f in k._PUBLIC},
    "cold_after": k._cache_is_cold(),
    "step": flat,
}))
"""


def probe(tmp_path, name: str, cores: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / name))
    done = subprocess.run([sys.executable, "-c", PROBE, cores], env=env, capture_output=True, text=True,
                          timeout=600, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="the helpers are forked only on two cores or more")
def test_helpers_compile_and_the_importer_loads_every_kernel_with_the_same_results(tmp_path):
    helped = probe(tmp_path, "helped", "all")
    # every public kernel came from the cache the helpers wrote: the importer compiled none
    assert all(n >= 1 for n in helped["hits"].values()), helped["hits"]
    assert not any(helped["misses"].values()), helped["misses"]
    assert helped["cold_after"] is False
    alone = probe(tmp_path, "alone", "one-core")  # no helper: this process compiles everything
    assert all(n >= 1 for n in alone["misses"].values()), alone["misses"]
    assert helped["step"] == alone["step"]
    again = probe(tmp_path, "helped", "all")  # a later import: the same cache, nothing compiled
    assert not any(again["misses"].values()) and again["step"] == helped["step"]
