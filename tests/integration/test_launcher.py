"""The pre-loaded launcher: children start by name with the heavy modules already loaded."""

import os
import sys
import types
from pathlib import Path

import pytest

from commflock.orchestrator.runtime.launcher import Child, Launcher

pytestmark = pytest.mark.integration


def report_loaded(queue) -> None:
    """In the child: which heavy modules are loaded (not merely lazily announced)."""
    kernels = sys.modules.get("commflock.agents.flocking.kernels")
    # type() and sys.modules only: any attribute of a lazy module would load it here
    queue.put({
        "kernels_loaded": type(kernels) is types.ModuleType,
        "numba": "numba" in sys.modules,
        "world": "commflock.world.process" in sys.modules,
        "lazy_class": type(kernels).__name__ if kernels is not None else None,
    })


def test_a_child_started_by_name_finds_the_kernels_loaded():
    launcher = Launcher()
    queue = launcher.ctx.SimpleQueue()
    child = launcher.add(Child("probe", 0, "test_launcher:report_loaded", (queue,)))
    launcher.start(child)
    try:
        seen = queue.get()
    finally:
        launcher.join([child], 30.0)
        launcher.stop_all(timeout_s=2.0)
    # The kernels' users import them lazily (commflock.agents.lazy); the forkserver must still have
    # loaded them before forking, or every agent would load numba on its first step.
    assert seen == {"kernels_loaded": True, "numba": True, "world": True, "lazy_class": "module"}
    assert child.process.exitcode == 0


def test_the_orchestrator_side_does_not_load_numba_to_prepare_a_flocking_run():
    import subprocess

    code = ("import sys; from commflock.orchestrator.scenarios import resolve_scenario; "
            "from commflock.agents.behavior import prepare_run; import commflock.orchestrator.runtime.run; "
            "prepare_run(resolve_scenario(None)); "
            "print(sorted(m for m in ('numba', 'pymunk', 'scipy.spatial', 'commflock.agents.flocking.kernels') "
            "if type(sys.modules.get(m)).__name__ == 'module'))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_children_run_single_threaded_blas_unless_the_user_chose(tmp_path):
    """A robot's linear algebra is small; a BLAS thread pool per process would spin on
    the cores the swarm shares. A value the user set is kept."""
    import subprocess

    tests = Path(__file__).parent
    script = tmp_path / "blas_probe.py"  # a script: multiprocessing needs a __main__ guard
    script.write_text(
        f"import sys; sys.path.insert(0, {str(tests)!r})\n"
        "from commflock.orchestrator.runtime.launcher import Child, Launcher\n"
        "def main():\n"
        "    launcher = Launcher(); queue = launcher.ctx.SimpleQueue()\n"
        "    child = launcher.add(Child('probe', 0, 'test_launcher:report_blas', (queue,)))\n"
        "    launcher.start(child); print(queue.get()); launcher.join([child], 30.0)\n"
        "if __name__ == '__main__': main()\n")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    seen = [subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                           env={**env, **extra}, cwd=tests.parents[1])
            for extra in ({}, {"OPENBLAS_NUM_THREADS": "2"})]
    assert all(done.returncode == 0 for done in seen), [done.stderr[-500:] for done in seen]
    assert seen[0].stdout.strip() == "('1', '1', '1')"
    assert seen[1].stdout.strip() == "('2', '1', '1')"


def report_blas(queue) -> None:
    """In the child: its BLAS thread settings."""
    import os

    queue.put(tuple(os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")))


def test_a_child_started_by_name_does_not_run_the_parents_main_script_again(tmp_path):
    """Multiprocessing re-runs the parent's main script in each child (7 ms of CPU each
    here); a named child needs nothing from it. A callable child still gets it."""
    import subprocess

    tests = Path(__file__).parent
    marks = tmp_path / "reruns"
    script = tmp_path / "main_probe.py"
    script.write_text(
        f"import os, sys; sys.path.insert(0, {str(tests)!r})\n"
        "from commflock.orchestrator.runtime.launcher import Child, Launcher\n"
        "if __name__ == '__mp_main__':  # this script, run again in a child\n"
        f"    open({str(marks)!r}, 'a').write('x')\n"
        "def callable_target(queue):\n"
        "    queue.put('callable')\n"
        "def main():\n"
        "    launcher = Launcher(); queue = launcher.ctx.SimpleQueue()\n"
        "    named = launcher.add(Child('probe', 0, 'test_launcher:report_blas', (queue,)))\n"
        "    launcher.start(named); print(queue.get()); launcher.join([named], 30.0)\n"
        "    print(os.path.exists(" + repr(str(marks)) + "))\n"
        "    other = launcher.add(Child('probe', 1, callable_target, (queue,)))\n"
        "    launcher.start(other); print(queue.get()); launcher.join([other], 30.0)\n"
        "    print(os.path.exists(" + repr(str(marks)) + "))\n"
        "if __name__ == '__main__': main()\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=tests.parents[1])
    assert done.returncode == 0, done.stderr[-800:]
    lines = done.stdout.split("\n")
    assert lines[1] == "False"  # the named child did not run the script
    assert lines[2:4] == ["callable", "True"]  # the callable one did, and found its target
