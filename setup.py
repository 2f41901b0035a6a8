"""The wheel's build step that carries numba's cache of the flocking kernels.

Everything else about the build is in pyproject.toml. After ``build_py`` has copied the
sources, a child interpreter imports the copied ``kernels.py``, whose import compiles
every public kernel (``commflock.agents.flocking.kernels.warm_up``), and numba writes its
index and machine code beside it in ``__pycache__``, which the wheel then holds. Numba
keys that index on the SHA-256 of ``kernels.py``'s bytes, its own version and each
entry's CPU, so an install on the machine that built it (``pip install .``) loads the
kernels on its first run, and anywhere else numba ignores the entries and compiles.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

# Imports the kernels from the build folder (argv[1]), not an installed commflock, and
# exits 0 only when numba's cache there holds every public kernel for this machine.
_COMPILE = """
import os, sys
sys.path.insert(0, sys.argv[1])
from commflock.agents.flocking import kernels
if not os.path.realpath(kernels.__file__).startswith(os.path.realpath(sys.argv[1]) + os.sep):
    sys.exit(f"imported {kernels.__file__}, not the build's kernels.py")
sys.exit(int(kernels._cache_is_cold()))
"""
_COMPILE_TIMEOUT_S = 1800.0


def cache_kernels(build_lib: Path) -> str | None:
    """Compile the flocking kernels into numba's cache beside their copy in ``build_lib``.

    Parameters
    ----------
    build_lib
        The folder ``build_py`` copied the package into.

    Returns
    -------
    str or None
        None when the cache holds every public kernel, else why not (one line).
    """
    cache = build_lib / "commflock" / "agents" / "flocking" / "__pycache__"
    for stale in cache.glob("kernels.*.nb?"):  # an earlier build's, from other bytes
        stale.unlink()
    # No NUMBA_CACHE_DIR, so numba's in-tree locator writes beside kernels.py; no
    # bytecode, which pip compiles at install itself.
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT")}
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    try:
        done = subprocess.run([sys.executable, "-c", _COMPILE, str(build_lib)], cwd=build_lib, env=env,
                              capture_output=True, text=True, timeout=_COMPILE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"{type(exc).__name__}: {exc}"
    if done.returncode == 0:
        return None
    lines = done.stderr.strip().splitlines()
    if lines:
        return lines[-1]
    return "numba's cache stayed cold" if done.returncode == 1 else f"exit status {done.returncode}"


class BuildPyWithKernelCache(build_py):
    """``build_py``, then the kernels compiled into the build (not for an editable install)."""

    def run(self) -> None:
        super().run()
        # An editable install's kernels.py is the checkout's: it compiles there on first use.
        if getattr(self, "editable_mode", False) or self.dry_run:
            return
        problem = cache_kernels(Path(self.build_lib))
        if problem is not None:
            print(f"commflock: the flocking kernels are not in the wheel ({problem}); "
                  "the first run compiles them", file=sys.stderr)


setup(cmdclass={"build_py": BuildPyWithKernelCache})
