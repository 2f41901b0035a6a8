"""The first `commflock run` after an install against later runs, for installs side by side.

Each install is a non-editable venv (``pip install`` of a ``git archive``), given to this
script as the install left it. A first run is made by putting numba's cache beside the
installed ``kernels.py`` back as the install left it (what the wheel carried, if anything)
and giving the run an empty ``COMMFLOCK_CACHE_DIR``; later runs keep both. The installs
take turns, run by run, so that a machine shared with others loads them alike:

    python bench/first_run.py /tmp/v-main /tmp/v-branch --repeats 3 --later 2

Per run it prints the wall time of the whole command [s], its own launch time and
simulated part ("simulated in") [s], the real-time factor and the load average; then
the medians per install and the ratio of each install's medians to the first one's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

SITE_KERNELS = "lib/python3.11/site-packages/commflock/agents/flocking/__pycache__"


def _kernel_cache(venv: Path) -> list[Path]:
    """numba's cache files beside the installed ``kernels.py``."""
    return sorted((venv / SITE_KERNELS).glob("kernels.*.nb?"))


def _as_installed(venv: Path, installed: dict[str, bytes]) -> None:
    """Put numba's cache beside the installed source back to ``installed`` (name -> bytes)."""
    for path in _kernel_cache(venv):
        path.unlink()
    for name, data in installed.items():
        (venv / SITE_KERNELS / name).write_bytes(data)


def one_run(venv: Path, cache_dir: str, scenario: str) -> dict[str, float]:
    """One ``commflock run`` of ``scenario``; its wall time and summary's figures [s]."""
    with tempfile.TemporaryDirectory(prefix="commflock-first-run-") as out:
        load = os.getloadavg()[0]
        start = time.monotonic()
        subprocess.run([str(venv / "bin" / "commflock"), "run", scenario, "--out", out, "--quiet"], check=True,
                       env=dict(os.environ, COMMFLOCK_CACHE_DIR=cache_dir), stdout=subprocess.DEVNULL)
        wall = time.monotonic() - start
        summary = json.loads((Path(out) / "summary.json").read_text())
    return {"wall": wall, "launch": summary["launch_s"], "simulated": summary["wall_time_s"],
            "rtf": summary["real_time_factor"], "load": load}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("venvs", nargs="+", type=Path, help="non-editable venvs; ratios are against the first")
    parser.add_argument("--repeats", type=int, default=3, help="first runs per install")
    parser.add_argument("--later", type=int, default=2, help="later runs after each first run")
    parser.add_argument("--scenario", default="fig4.7")
    args = parser.parse_args()
    rows: dict[tuple[Path, str], list[dict[str, float]]] = {}
    installed = {venv: {path.name: path.read_bytes() for path in _kernel_cache(venv)} for venv in args.venvs}
    for venv in args.venvs:
        print(f"{str(venv)[-28:]:28s} installed with {len(installed[venv])} numba cache files")
    print(f"{'install':28s} {'run':5s} {'wall':>6s} {'launch':>6s} {'sim':>6s} {'RTF':>5s} {'load':>5s}")
    for _ in range(args.repeats):
        caches = {venv: tempfile.mkdtemp(prefix="commflock-cache-") for venv in args.venvs}
        for kind in ["first"] + ["later"] * args.later:
            for venv in args.venvs:
                if kind == "first":
                    _as_installed(venv, installed[venv])
                row = one_run(venv, caches[venv], args.scenario)
                rows.setdefault((venv, kind), []).append(row)
                print(f"{str(venv)[-28:]:28s} {kind:5s} {row['wall']:6.1f} {row['launch']:6.1f} "
                      f"{row['simulated']:6.1f} {row['rtf']:5.2f} {row['load']:5.1f}", flush=True)
    print("medians (ratio to the first install's)")
    for kind in ("first", "later"):
        base = {k: statistics.median(r[k] for r in rows[(args.venvs[0], kind)]) for k in ("wall", "launch", "simulated")}
        for venv in args.venvs:
            med = {k: statistics.median(r[k] for r in rows[(venv, kind)]) for k in ("wall", "launch", "simulated")}
            print(f"{str(venv)[-28:]:28s} {kind:5s} " + " ".join(
                f"{k} {med[k]:.1f} s ({med[k] / base[k]:.2f})" for k in med))


if __name__ == "__main__":
    main()
