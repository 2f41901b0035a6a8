"""Runs that cannot go on end at once, with a non-zero status and the reason in summary.json.

Every run here is the real command line in its own process, on real files: a child that
cannot start, a crash loop past the restart limit, a world that stops early, two runs
into one folder, folders that cannot be written, a disk that fills up.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from commflock.bus import keys
from commflock.bus.log import read_log
from commflock.bus.messages import Stop, encode
from commflock.bus.session import BLOCK, free_loopback_endpoint
from common import open_client, processes_of_run, wait_tick

pytestmark = pytest.mark.integration

TESTS = Path(__file__).resolve().parents[1]

HOLD = """name = "{name}"
seed = 3
duration_s = {duration}
[world]
bounds = [-6.0, -6.0, 6.0, 6.0]
[[groups]]
count = {agents}
behavior = "{behavior}"
radius_m = 0.2
start = {{ kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 3 }}
"""


def _scenario(folder: Path, *, name: str = "ending", duration: float = 300.0, agents: int = 6,
              behavior: str = "hold", extra: str = "") -> Path:
    path = folder / f"{name}.toml"
    path.write_text(HOLD.format(name=name, duration=duration, agents=agents, behavior=behavior) + extra)
    return path


def _env(state: Path) -> dict[str, str]:
    # the plug-in behaviors live in tests/: the orchestrator's sys.path reaches the fork server
    return {**os.environ, "COMMFLOCK_STATE_DIR": str(state),
            "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}


def _start(scenario: Path, out: Path, state: Path, *args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(scenario), "--quiet",
                             "--out", str(out), *args], env=_env(state), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def _finish(proc: subprocess.Popen, timeout_s: float = 120.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError(f"the run did not end within {timeout_s} s") from None
    return proc.returncode, out, err


def _ended(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())["ended"]


def _error_lines(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("commflock: error:")]


class _Tokens:
    """The liveliness tokens of one process of a run, as a client sees them come and go."""

    def __init__(self, session, run: str, name: str) -> None:
        self.present = threading.Event()
        self.gone = threading.Event()
        role, ident = name.split("/")
        self.sub = session.liveliness().declare_subscriber(keys.alive(run, role, ident), self._on, history=True)

    def _on(self, sample) -> None:
        import zenoh

        if sample.kind == zenoh.SampleKind.PUT:
            self.gone.clear()
            self.present.set()
        else:
            self.present.clear()
            self.gone.set()


@contextlib.contextmanager
def _tmpfs(path: Path, size: str, *, readonly: bool = False):
    """A real tmpfs of ``size`` mounted at ``path`` (skips the test where mounting is not allowed)."""
    path.mkdir(parents=True)
    options = f"size={size}" + (",ro" if readonly else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.strip() or done.returncode}): needs root")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _fill(folder: Path) -> None:
    """Write into ``folder`` until its disk is full."""
    with open(folder / "filler", "wb") as fh:
        try:
            while True:
                fh.write(b"\0" * 65536)
                fh.flush()
        except OSError:
            pass


def test_a_behavior_that_cannot_start_ends_the_run_at_once_naming_the_process(tmp_path):
    scenario = _scenario(tmp_path, name="broken", duration=2.0, agents=3, behavior="plugin_behaviors:BrokenAtStart")
    code, _, err = _finish(_start(scenario, tmp_path / "out", tmp_path / "state"), timeout_s=60.0)
    assert code == 1, err
    assert "this behavior cannot start" in err  # the child's own traceback reached the terminal
    [line] = _error_lines(err)
    assert "child failed at launch" in line and "exited with status 1 during launch" in line
    ended = _ended(tmp_path / "out")
    assert ended["reason"] == "child failed at launch" and ended["ticks_done"] == 0 and ended["ticks_planned"] == 20
    assert ended["detail"].startswith("agent/") and ended["detail"].endswith("exited with status 1 during launch")
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "launch" and e["target"] == "world/0" for e in events)  # the world never started


def test_an_agent_that_hangs_in_its_start_up_ends_the_launch_once_nothing_progresses(tmp_path):
    scenario = _scenario(tmp_path, name="hangs", duration=2.0, agents=3, behavior="plugin_behaviors:HangsAtStart",
                         extra="[supervision]\nlaunch_stall_s = 3\n")
    code, _, err = _finish(_start(scenario, tmp_path / "out", tmp_path / "state"), timeout_s=90.0)
    assert code == 1, err
    [line] = _error_lines(err)
    assert "launch timeout" in line and "agent/1 did not come up" in line, line
    ended = _ended(tmp_path / "out")
    assert ended["reason"] == "launch timeout" and ended["ticks_done"] == 0, ended
    assert ended["detail"].startswith("agent/1 did not come up"), ended
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "launch" and e["target"] == "world/0" for e in events)  # the world never started
    run = json.loads((tmp_path / "out" / "summary.json").read_text())["run"]
    assert not processes_of_run(run), "a process of the run outlived it"


def test_a_world_that_keeps_dying_ends_the_run_at_the_restart_limit(tmp_path):
    endpoint = free_loopback_endpoint()
    scenario = _scenario(tmp_path, name="crashloop", extra="[supervision]\nmax_restarts = 2\nrestart_window_s = 600\n")
    proc = _start(scenario, tmp_path / "out", tmp_path / "state", "--listen", endpoint, "--run-name", "crashloop")
    try:
        with open_client(endpoint, run="crashloop", state=tmp_path / "state") as session:
            world = _Tokens(session, "crashloop", "world/0")
            for _ in range(3):  # two restarts allowed; the third death is past the limit
                assert world.present.wait(60), "the world did not come (back) up"
                [pid] = [p.pid for p in processes_of_run("crashloop") if "commflock world 0" in p.cmdline()[0]]
                os.kill(pid, signal.SIGKILL)  # an unplanned death, as a crash is
                assert world.gone.wait(60)
            code, _, err = _finish(proc, timeout_s=60.0)
            world.sub.undeclare()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code == 1, err
    ended = _ended(tmp_path / "out")
    assert ended["reason"] == "restart limit" and "world/0" in ended["detail"] and "max_restarts = 2" in ended["detail"]
    assert ended["ticks_done"] < ended["ticks_planned"] == 3000
    assert "restart limit" in _error_lines(err)[0]
    assert processes_of_run("crashloop") == []


def test_a_world_that_stops_early_is_not_a_success(tmp_path):
    endpoint = free_loopback_endpoint()
    proc = _start(_scenario(tmp_path, name="early"), tmp_path / "out", tmp_path / "state", "--listen", endpoint,
                  "--run-name", "early")
    try:
        # the orchestrator's login (only it may put control actions): as if it sent the stop
        with open_client(endpoint, run="early", state=tmp_path / "state", identity="orchestrator") as session:
            wait_tick(session, "early", 5)
            # the world and the agents stop cleanly (status 0) long before their 3000 ticks
            session.declare_publisher(keys.control_stop("early"), congestion_control=BLOCK).put(
                encode(Stop(seq=0)))
            code, _, err = _finish(proc, timeout_s=60.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code == 1, err
    ended = _ended(tmp_path / "out")
    assert ended["reason"] == "world exited early"
    assert 5 <= ended["ticks_done"] < ended["ticks_planned"] == 3000
    assert f"at tick {ended['ticks_done']} of 3000" in ended["detail"]


def test_a_completed_run_says_so(tmp_path):
    code, out, err = _finish(_start(_scenario(tmp_path, duration=1.0), tmp_path / "out", tmp_path / "state"))
    assert code == 0, err
    assert _ended(tmp_path / "out") == {"reason": "completed", "detail": None, "ticks_done": 10, "ticks_planned": 10}
    assert not (tmp_path / "out" / ".commflock-reserve").exists()


def test_a_second_run_into_the_same_folder_is_refused_and_touches_nothing(tmp_path):
    endpoint = free_loopback_endpoint()
    scenario = _scenario(tmp_path)
    first = _start(scenario, tmp_path / "out", tmp_path / "state", "--listen", endpoint, "--run-name", "first")
    try:
        with open_client(endpoint, run="first", state=tmp_path / "state") as session:
            wait_tick(session, "first", 5)
            code, _, err = _finish(_start(scenario, tmp_path / "out", tmp_path / "state", "--run-name", "second"),
                                   timeout_s=60.0)
            assert code == 2 and err.count("\n") == 1, err
            assert "output folder of a live run (run first" in err
            wait_tick(session, "first", 10)  # the first run goes on
            first.send_signal(signal.SIGINT)
            first_code, _, first_err = _finish(first, timeout_s=60.0)
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
    assert first_code == 130, first_err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["run"] == "first" and summary["ended"]["reason"] == "interrupted"
    assert summary["agents"]["alive_at_end"] == 6
    log = read_log(tmp_path / "out" / "log.mcap")
    assert not log.truncated and not log.corrupt and log.metadata["run"] == "first"
    assert {r.key.split("/")[1] for r in log.records} == {"first"}
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert [e["seq"] for e in events] == list(range(len(events)))  # one writer


def test_a_run_name_that_is_live_is_refused(tmp_path):
    endpoint = free_loopback_endpoint()
    scenario = _scenario(tmp_path)
    first = _start(scenario, tmp_path / "a", tmp_path / "state", "--listen", endpoint, "--run-name", "twin")
    try:
        with open_client(endpoint, run="twin", state=tmp_path / "state") as session:
            wait_tick(session, "twin", 3)
            code, _, err = _finish(_start(scenario, tmp_path / "b", tmp_path / "state", "--run-name", "twin"),
                                   timeout_s=60.0)
            assert code == 2 and err.count("\n") == 1, err
            assert "--run-name twin: a live run of that name" in err
            assert not (tmp_path / "b").exists()
            first.send_signal(signal.SIGTERM)
            assert _finish(first, timeout_s=60.0)[0] == 130
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)


@pytest.mark.parametrize("case", ["out-read-only", "out-full", "state-read-only"])
def test_folders_that_cannot_be_written_are_refused_before_launch(tmp_path, case):
    out, state = tmp_path / "out", tmp_path / "state"
    with _tmpfs(tmp_path / "mnt", "1m", readonly=case.endswith("read-only")) as mnt:
        if case == "out-full":
            _fill(mnt)
        if case.startswith("out"):
            out = mnt
        else:
            state = mnt / "state"
        code, _, err = _finish(_start(_scenario(tmp_path, duration=2.0), out, state, "--run-name", f"refused-{case}"),
                               timeout_s=60.0)
        assert code == 2 and err.count("\n") == 1, err
        assert err.startswith("commflock: error: ")
        if case.startswith("out"):
            assert f"--out {mnt}: cannot write there" in err
            assert not (mnt / "log.mcap").exists() and not (mnt / "events.jsonl").exists()
        else:
            assert "state folder" in err and "COMMFLOCK_STATE_DIR" in err
            assert not (out / "log.mcap").exists()
    assert processes_of_run(f"refused-{case}") == []


def test_a_full_disk_ends_the_run_with_the_log_up_to_its_last_chunk(tmp_path):
    with _tmpfs(tmp_path / "small", "2m") as out:
        code, _, err = _finish(_start(_scenario(tmp_path, name="fills"), out, tmp_path / "state",
                                      "--run-name", "fills"), timeout_s=180.0)
        assert code == 1, err
        ended = _ended(out)
        assert ended["reason"] == "disk full" and 0 < ended["ticks_done"] < ended["ticks_planned"]
        assert "disk full" in _error_lines(err)[-1]
        log = read_log(out / "log.mcap")
        assert log.truncated and not log.corrupt and len(log.records) > 0
        if (out / "trajectories.csv").exists():
            assert "trajectories.csv" not in ended.get("not_written", [])
        else:
            assert ended["not_written"] == ["trajectories.csv"]
    assert processes_of_run("fills") == []


def test_ps_lists_the_pid_a_restarted_world_has_now(tmp_path):
    endpoint = free_loopback_endpoint()
    extra = '[[faults]]\naction = "restart"\ntarget = "world"\nat_tick = 5\n'
    proc = _start(_scenario(tmp_path, name="psrestart", extra=extra), tmp_path / "out", tmp_path / "state",
                  "--listen", endpoint, "--run-name", "psrestart")
    try:
        with open_client(endpoint, run="psrestart", state=tmp_path / "state") as session:
            wait_tick(session, "psrestart", 30)  # well after the restart at tick 5
            [world] = [p for p in processes_of_run("psrestart") if "commflock world 0" in p.cmdline()[0]]
            listed = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "ps"], env=_env(tmp_path / "state"),
                                    capture_output=True, text=True, timeout=60)
            agents = {p.pid for p in processes_of_run("psrestart") if "commflock agent" in p.cmdline()[0]}
            proc.send_signal(signal.SIGINT)
            assert _finish(proc, timeout_s=60.0)[0] == 130
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    lines = dict(re.findall(r"^\s+(\S+)\s+pid (\d+)$", listed.stdout, re.MULTILINE))
    assert int(lines["world/0"]) == world.pid, listed.stdout
    assert {int(v) for k, v in lines.items() if k.startswith("agent/")} == agents
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    first_world = next(e["detail"]["pid"] for e in events if e["kind"] == "launch" and e["target"] == "world/0")
    assert first_world != world.pid  # it was restarted


def test_ctrl_c_during_launch_starts_nothing_more(tmp_path):
    endpoint = free_loopback_endpoint()
    # agent 5 is to join from elsewhere and never does: the launch waits for it
    proc = _start(_scenario(tmp_path, name="early-stop"), tmp_path / "out", tmp_path / "state",
                  "--listen", endpoint, "--run-name", "early-stop", "--remote-agents", "5")
    try:
        with open_client(endpoint, run="early-stop", state=tmp_path / "state") as session:
            recorder = _Tokens(session, "early-stop", "recorder/0")
            assert recorder.present.wait(60)
            proc.send_signal(signal.SIGINT)  # launching: the world is not started
            code, _, err = _finish(proc, timeout_s=30.0)
            recorder.sub.undeclare()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert code == 130, err
    ended = _ended(tmp_path / "out")
    assert ended["reason"] == "interrupted" and ended["ticks_done"] == 0
    events = [json.loads(x) for x in (tmp_path / "out" / "events.jsonl").read_text().splitlines()]
    assert not any(e["kind"] == "launch" and e["target"] == "world/0" for e in events)
    assert list(read_log(tmp_path / "out" / "log.mcap").iter_messages("commflock/*/world/state")) == []
    assert processes_of_run("early-stop") == []
