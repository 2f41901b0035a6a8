"""Unit tests run in this process: a zenoh session, a multiprocessing child or another
Python interpreter started from one is an error that says to move the test."""

import multiprocessing.process
import subprocess
import sys

import pytest
import zenoh

WHERE = "a unit test may not {what}: move it to tests/integration/"


@pytest.fixture(autouse=True)
def _in_process_only(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(what):
        def call(*args, **kwargs):
            raise RuntimeError(WHERE.format(what=what))
        return call

    monkeypatch.setattr(zenoh, "open", refuse("open a zenoh session"))
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", refuse("start a process"))
    popen_init = subprocess.Popen.__init__

    def popen(self, args, *rest, **kwargs):
        # Other programs (fontconfig's fc-list under matplotlib, the import linter) are
        # fine; a Python interpreter here is a CLI run, which belongs to integration.
        program = args if isinstance(args, (str, bytes)) else args[0]
        if str(program) == sys.executable:
            raise RuntimeError(WHERE.format(what="start a Python interpreter"))
        popen_init(self, args, *rest, **kwargs)

    monkeypatch.setattr(subprocess.Popen, "__init__", popen)
    # The CLI starts the fork server early for swarm commands so that its imports overlap
    # the orchestrator's; a unit test's swarm is faked, so there is nothing to warm up.
    from commflock.orchestrator.runtime import launcher

    monkeypatch.setattr(launcher, "warm_up", lambda: None)
