"""Two hosts on one machine: two network namespaces joined by a veth pair.

Host A holds the run (world, radio, recorder, its agents) with its router on loopback and
a gateway router with mTLS on the link; host B holds a router with mTLS, logins and the
access control of docs/security.md, and the remote agents. Each side reaches the other only
through the pair's two addresses, as two machines on a cable would.

Used by tests/integration/test_two_hosts.py and ``bench/scale.py --two-hosts``. Run as a
script, ``python tests/twohosts.py wait-tick ENDPOINT RUN K`` waits (inside a namespace)
until the run's clock reaches tick K.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["unavailable_reason", "Host", "HostPair", "TwoHostSwarm", "start_two_hosts", "RUN_ROUTER", "GATEWAY_PORT"]

CLI = (sys.executable, "-m", "commflock.orchestrator.cli")
RUN_ROUTER = "tcp/127.0.0.1:7447"  # the run's own router, on host A's loopback only
GATEWAY_PORT = 7448  # host A's door on the link
SITE_B_PORT = 7447  # host B's router, where its agents connect
STOP_S = 30.0  # bounded wait for a stopped process


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def unavailable_reason() -> str | None:
    """Why network namespaces cannot be made here (None when they can): not root, no ``ip``,
    or a sandbox refusing them (the probe namespace is made and removed at once)."""
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2): network namespaces not available"
    if os.geteuid() != 0:
        return "not root: creating network namespaces needs CAP_SYS_ADMIN"
    probe = f"cf-probe-{os.getpid()}"
    made = _ip("netns", "add", probe, check=False)
    if made.returncode != 0:
        return f"'ip netns add' refused: {made.stderr.strip()}"
    _ip("netns", "del", probe, check=False)
    return None


@dataclass(frozen=True)
class Host:
    """One network namespace standing for a machine, with its address on the link."""

    netns: str
    address: str

    def popen(self, *args: str, env: dict[str, str] | None = None, module: tuple[str, ...] = CLI,
              **kw) -> subprocess.Popen:
        """``commflock ARGS`` (or ``module``) run inside this host, in its own process group.

        ``env`` is added to this process's environment (``ip netns exec`` keeps it).
        """
        return subprocess.Popen(["ip", "netns", "exec", self.netns, *module, *args],
                                env={**os.environ, **(env or {})}, start_new_session=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


class HostPair:
    """Two namespaces ``cf-a-<pid>`` and ``cf-b-<pid>`` on a private /30, removed on exit.

    The subnet 10.213.<pid mod 256>.0/30 lives only inside the two namespaces, whose
    routing tables are their own, so it cannot clash with the machine's networks.
    """

    def __init__(self) -> None:
        pid = os.getpid()
        net = f"10.213.{pid % 256}"
        self.a = Host(f"cf-a-{pid}", f"{net}.1")
        self.b = Host(f"cf-b-{pid}", f"{net}.2")
        self._veth = (f"cfa{pid}", f"cfb{pid}")  # interface names hold 15 characters
        self._made: list[str] = []

    def __enter__(self) -> "HostPair":
        try:
            for host in (self.a, self.b):
                _ip("netns", "add", host.netns)
                self._made.append(host.netns)
                _ip("-n", host.netns, "link", "set", "lo", "up")
            va, vb = self._veth
            _ip("link", "add", va, "netns", self.a.netns, "type", "veth", "peer", "name", vb, "netns", self.b.netns)
            for host, dev in ((self.a, va), (self.b, vb)):
                _ip("-n", host.netns, "addr", "add", f"{host.address}/30", "dev", dev)
                _ip("-n", host.netns, "link", "set", dev, "up")
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop what still runs inside the namespaces (only processes started there), then remove them."""
        for netns in self._made:
            pids = _ip("netns", "pids", netns, check=False).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except ProcessLookupError:
                    pass
        for netns in reversed(self._made):
            _ip("netns", "del", netns, check=False)  # the veth pair goes with its namespaces
        self._made.clear()

    @staticmethod
    def exists(netns: str) -> bool:
        """Whether the namespace ``netns`` is listed by ``ip netns``."""
        return netns in _ip("netns", "list", check=False).stdout.split()


@dataclass
class TwoHostSwarm:
    """The processes of one run across the pair; ``stop`` ends those still running."""

    run: subprocess.Popen
    gateway: subprocess.Popen
    router_b: subprocess.Popen
    agents: list[subprocess.Popen] = field(default_factory=list)
    outputs: dict[str, tuple[str, str]] = field(default_factory=dict)

    def processes(self) -> dict[str, subprocess.Popen]:
        return {"run": self.run, "gateway": self.gateway, "router_b": self.router_b,
                **{f"agent-{i}": p for i, p in enumerate(self.agents)}}

    def wait_run(self, timeout: float) -> int:
        """Wait for host A's ``commflock run`` to end; its exit status."""
        out, err = self.run.communicate(timeout=timeout)
        self.outputs["run"] = (out, err)
        return self.run.returncode

    def stop(self) -> None:
        """SIGTERM (then SIGKILL) to every process still running, each by its own group."""
        for name, p in self.processes().items():
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
            try:
                out, err = p.communicate(timeout=STOP_S)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                out, err = p.communicate()
            self.outputs.setdefault(name, (out, err))


def security_init(folder: Path, remote: tuple[int, ...], pair: HostPair) -> Path:
    """``commflock security-init`` for the two sites and the remote agents, naming the link's addresses."""
    ids = ",".join(str(i) for i in remote)
    subprocess.run([*CLI, "security-init", str(folder), "--agents", ids, "--sites", "site-a,site-b",
                    "--hosts", f"{pair.a.address},{pair.b.address}"], check=True, capture_output=True)
    return folder


def _readline_listening(p: subprocess.Popen, what: str) -> None:
    line = p.stdout.readline()
    if not line.startswith("router listening"):
        p.kill()
        raise RuntimeError(f"{what} did not start: {line}{p.stderr.read()}")


def start_two_hosts(pair: HostPair, scenario: Path, run_name: str, remote: tuple[int, ...], out: Path,
                    work: Path, *, secrets: Path | None = None) -> TwoHostSwarm:
    """Start the commands of docs/multi-machine.md: the run and a gateway on A, router and agents on B.

    Parameters
    ----------
    scenario : Path
        The scenario file both hosts load.
    remote : tuple of int
        Agent ids run on host B.
    out : Path
        Host A's output folder (summary.json, trajectories.csv, log.mcap).
    work : Path
        Folder for the state folders of each side and, unless ``secrets``, the credentials.
    """
    secrets = secrets or security_init(work / "secrets", remote, pair)
    tls = lambda name: ("--tls-ca", str(secrets / "ca.pem"), "--tls-cert", str(secrets / f"{name}.pem"),  # noqa: E731
                        "--tls-key", str(secrets / f"{name}.key"))
    env_a = {"COMMFLOCK_STATE_DIR": str(work / "state-a")}
    env_b = {"COMMFLOCK_STATE_DIR": str(work / "state-b")}
    gateway = f"tls/{pair.a.address}:{GATEWAY_PORT}"
    site_b = f"tls/{pair.b.address}:{SITE_B_PORT}"
    ids = ",".join(str(i) for i in remote)
    started: list[subprocess.Popen] = []
    try:
        run = pair.a.popen("run", str(scenario), "--quiet", "--run-name", run_name, "--listen", RUN_ROUTER,
                           "--remote-agents", ids, "--out", str(out), env=env_a)
        started.append(run)
        gw = pair.a.popen("router", "--listen", gateway, "--connect", RUN_ROUTER, *tls("site-a"), env=env_a)
        started.append(gw)
        router_b = pair.b.popen("router", "--listen", site_b, "--connect", gateway, *tls("site-b"),
                                "--usrpwd-dict", str(secrets / "usrpwd.txt"), "--acl-run", run_name,
                                "--acl-agents", ids, "--acl-routers", "site-a", "--acl-match", "both", env=env_b)
        started.append(router_b)
        _readline_listening(gw, "host A's gateway router")
        _readline_listening(router_b, "host B's router")
        swarm = TwoHostSwarm(run, gw, router_b)
        for i in remote:
            swarm.agents.append(pair.b.popen(
                "agent", "--connect", site_b, "--run", run_name, "--id", str(i), "--scenario", str(scenario),
                *tls(f"agent-{i}"), "--user", f"agent-{i}", "--password-file", str(secrets / "passwords" / f"agent-{i}"),
                env=env_b))
            started.append(swarm.agents[-1])
        return swarm
    except BaseException:
        for p in started:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.communicate()
        raise


def wait_tick_in(host: Host, run_name: str, k: int, timeout: float = 120.0) -> None:
    """Block until the run's clock reaches tick ``k``, watched by a client inside ``host``."""
    p = host.popen("wait-tick", RUN_ROUTER, run_name, str(k), module=(sys.executable, str(Path(__file__))))
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        raise AssertionError(f"tick {k} of run {run_name} not seen in {timeout:g} s") from None
    if p.returncode != 0:
        raise AssertionError(f"waiting for tick {k} failed: {err.strip()}")


def _wait_tick_main(endpoint: str, run_name: str, k: str) -> int:
    from common import open_client, wait_tick

    with open_client(endpoint) as session:
        wait_tick(session, run_name, int(k))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "wait-tick":
        sys.exit(_wait_tick_main(*sys.argv[2:]))
    sys.exit("usage: python tests/twohosts.py wait-tick ENDPOINT RUN K")
