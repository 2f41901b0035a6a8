"""The fork server: children start by name with the heavy modules already loaded."""

import json
import os
import signal
import subprocess
import sys
import types
from pathlib import Path

import psutil
import pytest

from commflock.orchestrator.runtime.forkserver import Spawn, shared_server
from commflock.orchestrator.runtime.launcher import Child, Launcher

pytestmark = pytest.mark.integration

HERE = Path(__file__).resolve().parent  # this module's folder: children import its targets by name
TESTS = HERE.parent  # tests/, where common.py is


def report_loaded(path: str) -> None:
    """In the child: which heavy modules are loaded (not merely lazily announced)."""
    kernels = sys.modules.get("commflock.agents.flocking.kernels")
    # type() and sys.modules only: any attribute of a lazy module would load it here
    Path(path).write_text(json.dumps({
        "kernels_loaded": type(kernels) is types.ModuleType,
        "numba": "numba" in sys.modules,
        "world": "commflock.world.process" in sys.modules,
        "lazy_class": type(kernels).__name__ if kernels is not None else None,
    }))


def report_frozen(path: str) -> None:
    """In the child: how many objects lie in the collector's permanent generation, and
    whether a full collection's walk reaches a module the fork server loaded."""
    import gc

    Path(path).write_text(json.dumps({"frozen": gc.get_freeze_count(),
                                      "numpy_walked": any(o is sys.modules["numpy"].__dict__
                                                          for o in gc.get_objects())}))


def report_warmed(path: str) -> None:
    """In the child: whether the fork server's warm-up left its work behind (and none was redone)."""
    from commflock.agents.behavior import _BEHAVIORS
    from commflock.bus.params import record_params
    from commflock.bus.settings import BEHAVIOR_SETTINGS

    before = record_params.cache_info()
    record_params(BEHAVIOR_SETTINGS["flocking"])
    after = record_params.cache_info()
    Path(path).write_text(json.dumps({"behaviors": sorted(_BEHAVIORS), "resolved": before.currsize,
                                      "redone": after.misses - before.misses}))


def report_nice(path: str) -> None:
    """In the child: its nice value and its parent's (the fork server's)."""
    Path(path).write_text(json.dumps({"child": os.getpriority(os.PRIO_PROCESS, 0),
                                      "server": os.getpriority(os.PRIO_PROCESS, os.getppid())}))


def exit_with(code: int) -> None:
    raise SystemExit(code)


def wait_for_signal() -> None:
    """In the child: block until a signal ends the process."""
    while True:
        signal.pause()


def read_to_eof(fifo: str) -> None:
    """In the child: read the named pipe ``fifo`` until its writer closes it, then exit 0.

    The writer's ``open`` returns only once this child has opened the pipe: the test's
    sign that the child is running its target.
    """
    with open(fifo, "rb") as pipe:
        pipe.read()


def _probe(tmp_path: Path, target: str) -> dict:
    """Run ``test_launcher:<target>`` in a child of the fork server; what it wrote, once it exited 0."""
    launcher = Launcher("probe-run")
    out = tmp_path / f"{target}.json"
    child = launcher.add(Child("probe", 0, f"test_launcher:{target}", (str(out),)))
    launcher.start(child)
    try:
        assert child.process.join(30.0)
    finally:
        launcher.stop_all(timeout_s=2.0)
    assert child.process.exitcode == 0
    return json.loads(out.read_text())


def test_a_child_started_by_name_finds_the_kernels_loaded(tmp_path):
    # The kernels' users import them lazily (commflock.agents.lazy); the fork server must
    # still have loaded them before forking, or every agent would load numba on its first step.
    seen = _probe(tmp_path, "report_loaded")
    assert seen == {"kernels_loaded": True, "numba": True, "world": True, "lazy_class": "module"}


def test_a_childs_collections_leave_the_preloaded_objects_alone(tmp_path):
    """The preload is frozen before the first fork: a child's collector never walks (and
    so never writes to, copying its pages) what the fork server loaded."""
    seen = _probe(tmp_path, "report_frozen")
    assert seen["frozen"] > 10_000 and not seen["numpy_walked"]


def test_children_start_with_the_behaviors_table_and_the_parameter_records_resolved(tmp_path):
    """The fork server's warm-up: a child finds the built-in behaviors registered and every
    record's fields resolved, and reading its group's record resolves nothing again."""
    seen = _probe(tmp_path, "report_warmed")
    assert {"hold", "flocking", "formation", "track"} <= set(seen["behaviors"])
    assert seen["resolved"] >= 12 and seen["redone"] == 0


def test_children_run_at_the_orchestrators_priority_whatever_the_server_took(tmp_path):
    """The fork server serves at a higher priority where permitted; its children never keep it."""
    seen = _probe(tmp_path, "report_nice")
    ours = os.getpriority(os.PRIO_PROCESS, 0)
    assert seen["child"] == ours and seen["server"] <= ours


def test_exit_codes_and_deaths_by_signal_reach_the_orchestrator(tmp_path):
    server = shared_server()
    exits = []
    three = server.spawn(Spawn("test_launcher:exit_with", (3,)), on_exit=lambda c: exits.append(c.pid))
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    waiting = server.spawn(Spawn("test_launcher:read_to_eof", (str(fifo),), title="commflock probe 1 run=codes"))
    assert three.join(30.0) and three.exitcode == 3
    assert exits == [three.pid]
    with open(fifo, "wb"):  # the child is in its target, titled
        assert psutil.Process(waiting.pid).cmdline()[0] == "commflock probe 1 run=codes"  # what `commflock ps` reads
        os.kill(waiting.pid, signal.SIGKILL)
    assert waiting.join(30.0) and waiting.exitcode == -signal.SIGKILL
    assert not waiting.is_alive()


def test_the_orchestrator_side_does_not_load_numba_to_prepare_a_flocking_run():
    code = ("import sys; from commflock.orchestrator.scenarios import resolve_scenario; "
            "from commflock.agents.behavior import prepare_run; import commflock.orchestrator.runtime.run; "
            "prepare_run(resolve_scenario(None)); "
            "print(sorted(m for m in ('numba', 'pymunk', 'scipy.spatial', 'commflock.agents.flocking.kernels') "
            "if type(sys.modules.get(m)).__name__ == 'module'))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def report_blas(path: str) -> None:
    """In the child: its BLAS thread settings."""
    Path(path).write_text(repr(tuple(os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS",
                                                                   "MKL_NUM_THREADS"))))


def _script(tmp_path: Path, name: str, body: str) -> Path:
    script = tmp_path / name
    script.write_text(f"import os, sys; sys.path[:0] = [{str(HERE)!r}, {str(TESTS)!r}]\n"
                      "from commflock.orchestrator.runtime.forkserver import ForkServer, Spawn\n" + body)
    return script


def test_children_run_single_threaded_blas_unless_the_user_chose(tmp_path):
    """A robot's linear algebra is small; a BLAS thread pool per process would spin on
    the cores the swarm shares. A value the user set is kept."""
    out = tmp_path / "blas"
    script = _script(tmp_path, "blas_probe.py",
                     "server = ForkServer()\n"
                     f"child = server.spawn(Spawn('test_launcher:report_blas', ({str(out)!r},)))\n"
                     f"child.join(30); print(open({str(out)!r}).read()); server.close()\n")
    env = {k: v for k, v in os.environ.items() if not k.endswith("_NUM_THREADS")}
    seen = [subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                           env={**env, **extra}, cwd=TESTS.parent)
            for extra in ({}, {"OPENBLAS_NUM_THREADS": "2"})]
    assert all(done.returncode == 0 for done in seen), [done.stderr[-500:] for done in seen]
    assert seen[0].stdout.strip() == "('1', '1', '1')"
    assert seen[1].stdout.strip() == "('2', '1', '1')"


def test_a_child_started_by_name_does_not_run_the_parents_main_script_again(tmp_path):
    """The fork server never imports the orchestrator's main script: each run of it marks a file."""
    marks = tmp_path / "runs"
    out = tmp_path / "blas"
    script = _script(tmp_path, "main_probe.py",
                     f"open({str(marks)!r}, 'a').write(str(os.getpid()) + '\\n')\n"
                     "if __name__ == '__main__':\n"
                     "    server = ForkServer()\n"
                     f"    child = server.spawn(Spawn('test_launcher:report_blas', ({str(out)!r},)))\n"
                     "    print(child.join(30), child.exitcode, child.pid); server.close()\n")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120,
                          cwd=TESTS.parent)
    assert done.returncode == 0, done.stderr[-800:]
    joined, exitcode, pid = done.stdout.split()
    assert (joined, exitcode) == ("True", "0") and out.exists()
    assert marks.read_text().split() != [pid] and len(marks.read_text().split()) == 1  # the script's own run only


def test_the_server_and_its_children_die_with_a_sigkilled_orchestrator(tmp_path):
    script = _script(tmp_path, "orphans.py",
                     "server = ForkServer()\n"
                     "child = server.spawn(Spawn('test_launcher:wait_for_signal'))\n"
                     "print(server.pid, child.pid, flush=True)\n"
                     "sys.stdin.read()\n")
    orchestrator = subprocess.Popen([sys.executable, str(script)], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True, cwd=TESTS.parent)
    try:
        line = orchestrator.stdout.readline()
        assert line, orchestrator.stderr.read()[-800:]
        procs = [psutil.Process(int(pid)) for pid in line.split()]
        assert all(p.is_running() for p in procs)
        orchestrator.kill()
        orchestrator.wait(10)
        gone, alive = psutil.wait_procs(procs, timeout=30)
        assert alive == []
    finally:
        if orchestrator.poll() is None:
            orchestrator.kill()
