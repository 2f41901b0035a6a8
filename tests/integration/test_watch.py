"""commflock watch: a live run drawn to watch.png and watch.html, and the watch ends with the run."""

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from PIL import Image

from commflock.bus.errors import CommflockError
from commflock.bus.session import free_loopback_endpoint
from commflock.orchestrator.views.watch import WatchOptions, watch_run

pytestmark = pytest.mark.integration

RUN = "watchme"


@dataclass
class LiveRun:
    name: str
    proc: subprocess.Popen
    env: dict
    base: Path
    endpoint: str


def _wait_for(predicate, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.1)


def _cli(*args):
    return [sys.executable, "-m", "commflock.orchestrator.cli", *args]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("watch")
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env.update(COMMFLOCK_STATE_DIR=str(base / "state"), MPLBACKEND="Agg")
    endpoint = free_loopback_endpoint()
    # real time (10 ticks a second) so the swarm leaves the cores to the watchers; stopped with SIGINT
    proc = subprocess.Popen(_cli("run", "hold", "--duration", "600", "--realtime", "--quiet", "--listen", endpoint,
                                 "--run-name", RUN, "--out", str(base / "run")),
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    live = LiveRun(RUN, proc, env, base, endpoint)
    try:
        registry = base / "state" / "runs" / f"{RUN}.json"
        _wait_for(lambda: registry.exists() or proc.poll() is not None, 60, "the run to register")
        assert proc.poll() is None, proc.stderr.read().decode()
        yield live
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _check_png(path):
    assert path.stat().st_size > 5000
    with Image.open(path) as img:
        img.verify()
    with Image.open(path) as img:
        assert img.format == "PNG" and img.width >= 300 and img.height >= 300
        colors = img.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colors is not None and len(colors) > 20  # bodies in several colours, not a blank frame


def test_once_writes_the_picture_and_the_page(live_run):
    out = live_run.base / "once"
    proc = subprocess.run(_cli("watch", RUN, "--once", "--out", str(out), "--scenario", "hold"),
                          env=live_run.env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "once" in proc.stdout and "Traceback" not in proc.stderr
    _check_png(out / "watch.png")
    page = (out / "watch.html").read_text()
    assert '<meta http-equiv="refresh" content="1">' in page
    assert 'src="watch.png?tick=' in page
    assert f"run {RUN}: tick " in page and "agents alive 6/6" in page and "contacts agent-agent 0" in page


def test_once_through_connect_without_scenario(live_run, monkeypatch):
    monkeypatch.setenv("COMMFLOCK_STATE_DIR", live_run.env["COMMFLOCK_STATE_DIR"])
    out = live_run.base / "plain"
    result = watch_run(RUN, WatchOptions(once=True, connect=(live_run.endpoint,), out_dir=out))
    assert result.reason == "once" and result.frames == 1 and result.rejected == 0 and result.last_tick >= 0
    assert result.png == out / "watch.png"
    _check_png(result.png)


def test_unknown_run_says_where_to_look(live_run, monkeypatch):
    monkeypatch.setenv("COMMFLOCK_STATE_DIR", live_run.env["COMMFLOCK_STATE_DIR"])
    with pytest.raises(CommflockError, match=f"no live run named 'nosuch'.*{RUN}"):
        watch_run("nosuch", WatchOptions(once=True))


def test_watch_follows_the_run_and_ends_with_it(live_run):
    """Runs last in this file: it stops the run."""
    out = live_run.base / "follow"
    watcher = subprocess.Popen(_cli("watch", RUN, "--interval", "0.2", "--out", str(out)), env=live_run.env,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        page = out / "watch.html"
        _wait_for(lambda: page.exists() and "tick" in page.read_text() or watcher.poll() is not None, 60,
                  "the first picture")
        assert watcher.poll() is None, watcher.stderr.read()
        first = page.read_text()
        _wait_for(lambda: page.read_text() != first, 30, "a redraw")
        live_run.proc.send_signal(signal.SIGINT)
        assert live_run.proc.wait(60) == 130
        stdout, stderr = watcher.communicate(timeout=30)
    finally:
        if watcher.poll() is None:
            watcher.kill()
            watcher.wait()
    assert watcher.returncode == 0, stderr
    assert "run ended" in stdout or "world gone" in stdout, stdout
    final = page.read_text()
    assert "run ended" in final or "world gone" in final
    _check_png(out / "watch.png")
