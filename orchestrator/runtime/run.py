"""Running a scenario: open the router, launch the swarm, supervise it, write the outputs.

Order of a run: the orchestrator opens a zenoh session in router mode on a free loopback
port; starts the recorder and waits for its liveliness token (so nothing is published
unrecorded); starts every agent, then the world, which waits for the agents' tokens and
ticks. The orchestrator watches every token, publishes ``events`` (launches, deaths with
their detection delay, faults, the end), shows progress, and when the world has
finished (or on Ctrl-C / SIGTERM) stops the agents, then the recorder, and computes
``summary.json`` and ``trajectories.csv`` from the log itself, so the summary can never
disagree with what was recorded.
"""

from __future__ import annotations

import json
import os
import secrets
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import zenoh

from commflock.bus import keys
from commflock.bus.messages import Clock, Control, Event, RejectCounter, WorldState, decode_as, encode
from commflock.bus.errors import ScenarioError
from commflock.bus.proc import run_cpus
from commflock.bus.scenario import FAULT_ACTIONS
from commflock.bus.scenario import Scenario
from commflock.bus.session import (BLOCK, LOW_LATENCY, LOW_LATENCY_MAX_AGENTS, BusConfig, free_loopback_endpoint, low_latency,
                         zenoh_config)
from commflock.orchestrator.runtime.faults import resolve_faults
from commflock.orchestrator.runtime.launcher import Child, Launcher
from commflock.orchestrator.runtime.live import register_run, unregister_run
from commflock.orchestrator.runtime.mission import Mission

__all__ = ["RunOptions", "RunResult", "run_scenario", "command_started", "Supervisor", "open_router"]


@dataclass(frozen=True)
class RunOptions:
    """How to run: output folder, progress display, bus endpoints."""

    out_dir: Path
    quiet: bool = False
    listen: tuple[str, ...] = ()
    run_name: str | None = None
    launch_timeout_s: float = 120.0
    progress: Callable[[dict], None] | None = None
    measure_pss: bool = False
    remote_agents: tuple[int, ...] = ()
    pin_agents: bool = True
    #: the local agents' links to the router on zenoh's low-latency transport
    #: (:data:`commflock.bus.session.LOW_LATENCY`; runs of more than ``LOW_LATENCY_MAX_AGENTS`` never)
    low_latency_agents: bool = True
    #: ``time.monotonic()`` at the command's start, from which ``launch_s`` counts (None:
    #: from the call of :func:`run_scenario`). ``commflock run`` passes
    #: :func:`command_started`, so its figure includes the interpreter's start and imports.
    started_at: float | None = None


@dataclass
class RunResult:
    run: str
    out_dir: Path
    summary: dict[str, Any]
    interrupted: bool = False


@dataclass
class TokenInfo:
    present: bool
    since_wall: float


class Supervisor:
    """Watches liveliness tokens of every role and records appearances and deaths."""

    def __init__(self, run: str, t0: float) -> None:
        self.run = run
        self.t0 = t0
        self.lock = threading.Condition()
        self.tokens: dict[str, TokenInfo] = {}
        self.deaths: list[tuple[str, float]] = []  # (role/id, wall time of disappearance)
        self.appearances: list[tuple[str, float]] = []

    def on_token(self, sample: zenoh.Sample) -> None:
        try:
            role, ident = keys.parse_alive(str(sample.key_expr))
        except ValueError:
            return
        name = f"{role}/{ident}"
        now = time.monotonic()
        with self.lock:
            present = sample.kind == zenoh.SampleKind.PUT
            self.tokens[name] = TokenInfo(present, now)
            (self.appearances if present else self.deaths).append((name, now))
            self.lock.notify_all()

    def present(self, name: str) -> bool:
        with self.lock:
            info = self.tokens.get(name)
            return bool(info and info.present)

    def wait_present(self, names: list[str], timeout_s: float, stop: threading.Event) -> bool:
        deadline = time.monotonic() + timeout_s
        with self.lock:
            while not all(self.tokens.get(n, TokenInfo(False, 0)).present for n in names):
                remaining = deadline - time.monotonic()
                if remaining <= 0 or stop.is_set():
                    return False
                self.lock.wait(min(remaining, 0.2))
        return True

    def count_present(self, role: str) -> int:
        with self.lock:
            return sum(1 for n, i in self.tokens.items() if i.present and n.startswith(role + "/"))

    def take_deaths(self) -> list[tuple[str, float]]:
        with self.lock:
            out, self.deaths = self.deaths, []
            return out

    def take_appearances(self) -> list[tuple[str, float]]:
        with self.lock:
            out, self.appearances = self.appearances, []
            return out


class _Progress:
    """Sim time, real-time factor, alive agents, collisions: rich on a TTY, lines otherwise."""

    def __init__(self, scenario: Scenario, quiet: bool) -> None:
        self.scenario = scenario
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.k = 0
        self.wall0 = time.monotonic()
        self.last_print = 0.0
        self.contacts = 0
        self.live: Any = None
        if not quiet and self.tty:
            from rich.live import Live

            self.live = Live(self._render(0), refresh_per_second=4, transient=False)
            self.live.start()

    def _line(self, alive: int) -> str:
        t = self.k * self.scenario.dt_s
        wall = max(1e-9, time.monotonic() - self.wall0)
        return (f"{self.scenario.name}: t={t:7.1f}/{self.scenario.duration_s:.1f} s  tick {self.k}/"
                f"{self.scenario.ticks}  RTF {t / wall:6.2f}  agents alive {alive}/{self.scenario.agent_count}"
                f"  contacts {self.contacts}")

    def _render(self, alive: int) -> Any:
        from rich.text import Text

        return Text(self._line(alive))

    def update(self, alive: int) -> None:
        if self.quiet:
            return
        if self.live is not None:
            self.live.update(self._render(alive))
        elif time.monotonic() - self.last_print > 2.0:
            self.last_print = time.monotonic()
            print(self._line(alive), file=sys.stderr, flush=True)

    def close(self, alive: int) -> None:
        if self.live is not None:
            self.live.update(self._render(alive))
            self.live.stop()
        elif not self.quiet:
            print(self._line(alive), file=sys.stderr, flush=True)


def _run_name(scenario: Scenario, given: str | None) -> str:
    if given:
        return keys.validate_run_name(given)
    safe = "".join(ch if ch.isalnum() or ch in "-_" else "-" for ch in scenario.name)[:32]
    return f"{safe}-{secrets.token_hex(3)}"


def run_scenario(scenario: Scenario, options: RunOptions) -> RunResult:
    """Run ``scenario`` end to end and write ``log.mcap``, ``summary.json``, ``trajectories.csv``."""
    from commflock.agents.behavior import prepare_run

    t_start = time.monotonic()
    cpu_start = time.process_time()  # the orchestrator's CPU, the in-process router's included
    Launcher.warm_up()  # the pre-loaded forkserver starts importing while we prepare
    try:
        prepare_run(scenario)
    except KeyError as exc:
        raise ScenarioError(scenario.source, "groups.behavior", str(exc.args[0])) from None
    out_dir = Path(options.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run = _run_name(scenario, options.run_name)
    scenario_dict = scenario.to_dict()
    log_path = out_dir / "log.mcap"
    stop = threading.Event()
    interrupted = [False]

    def on_signal(signum: int, frame: object) -> None:
        interrupted[0] = True
        stop.set()

    old_handlers = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    launcher = Launcher()
    supervisor = Supervisor(run, t_start)
    progress = _Progress(scenario, options.quiet)
    timings: dict[str, Any] = {}
    if options.started_at is not None:
        timings["prelaunch_s"] = t_start - options.started_at  # interpreter, imports, scenario
    try:
        fast_agents = options.low_latency_agents and scenario.agent_count <= LOW_LATENCY_MAX_AGENTS
        session, listen = open_router(options.listen, LOW_LATENCY if fast_agents else ())
        client_bus = BusConfig(mode="client", connect=tuple(_connectable(e) for e in listen))
        agent_bus = low_latency(client_bus) if fast_agents else client_bus
        timings["agent_transport"] = "low-latency" if fast_agents else "ordinary"
        with session:
            events = _EventPublisher(session, run, t_start, out_dir)
            token_sub = session.liveliness().declare_subscriber(keys.alive_all(run), supervisor.on_token,
                                                                history=True)
            clock_state = {"k": 0}
            rejected = RejectCounter()

            def on_clock(sample: zenoh.Sample) -> None:
                try:
                    msg = decode_as(sample.payload.to_bytes(), Clock)
                    clock_state["k"] = msg.k
                    events.k = msg.k
                except Exception as exc:  # counted, never raised on zenoh's thread
                    rejected.reject(exc)

            clock_sub = session.declare_subscriber(keys.clock(run), on_clock)
            latest_state: dict[str, Any] = {}

            def on_state(sample: zenoh.Sample) -> None:
                latest_state["payload"] = sample.payload.to_bytes()  # decoded only if the world dies

            def last_state() -> dict | None:
                payload = latest_state.get("payload")
                if payload is None:
                    return None
                try:
                    return decode_as(payload, WorldState).to_wire()
                except Exception as exc:
                    rejected.reject(exc)
                    return None

            live: list[tuple[str, str]] = []

            def on_control(sample: zenoh.Sample) -> None:
                try:
                    msg = decode_as(sample.payload.to_bytes(), Control)
                except Exception as exc:
                    rejected.reject(exc)
                    return
                parts = msg.command.split()
                if len(parts) == 3 and parts[0] == "fault" and parts[1] in FAULT_ACTIONS:
                    live.append((parts[1], parts[2]))

            state_sub = session.declare_subscriber(keys.world_state(run), on_state)
            control_sub = session.declare_subscriber(keys.control(run), on_control)
            recorder = launcher.add(Child("recorder", 0, "commflock.orchestrator.runtime.recorder:main", (run, str(log_path), client_bus),
                                          {"dt_s": scenario.dt_s,
                                           "metadata": {"scenario": scenario.name, "seed": scenario.seed,
                                                        "run": run, "mode": scenario.mode,
                                                        "scenario_json": json.dumps(scenario_dict)}}))
            launcher.start(recorder)
            agents = []
            cpus = run_cpus() if options.pin_agents else []
            for i in range(scenario.agent_count):
                if i in options.remote_agents:
                    continue  # joins from elsewhere with 'commflock agent'
                # Round-robin over our CPUs (commflock.bus.proc.pin_to_cpu says why); a restart keeps it.
                pin = {"cpu": cpus[len(agents) % len(cpus)]} if len(cpus) > 1 else {}
                child = launcher.add(Child("agent", i, "commflock.agents.process:main", (run, i, scenario_dict, agent_bus), pin))
                launcher.start(child)
                agents.append(child)
            timings["spawn_s"] = time.monotonic() - t_start  # every agent process forked
            if scenario.radio.enabled:
                radio = launcher.add(Child("radio", 0, "commflock.radio.process:main", (run, scenario_dict, client_bus)))
                launcher.start(radio)
            if options.remote_agents and not options.quiet:
                print(f"run {run}: waiting for remote agents {list(options.remote_agents)} on "
                      f"{', '.join(listen)}", file=sys.stderr, flush=True)
            # The recorder comes up while the agents do; the world, which publishes first,
            # starts only when both are there, so nothing goes out unrecorded.
            if not supervisor.wait_present(["recorder/0"], options.launch_timeout_s, stop):
                raise RuntimeError("the recorder did not come up")
            supervisor.wait_present([c.name for c in agents] + [f"agent/{i}" for i in options.remote_agents],
                                    options.launch_timeout_s, stop)
            timings["launch_s"] = time.monotonic() - (t_start if options.started_at is None else options.started_at)
            events.put("launch", "recorder/0", pid=recorder.pid)
            for child in agents:
                events.put("launch", child.name, pid=child.pid)
            if scenario.radio.enabled:
                supervisor.wait_present(["radio/0"], options.launch_timeout_s, stop)
                events.put("launch", "radio/0", pid=radio.pid)
            plan = resolve_faults(scenario)
            barriers = tuple(sorted({f.tick for f in plan})) if scenario.mode == "lockstep" else ()
            world = launcher.add(Child("world", 0, "commflock.world.process:main", (run, scenario_dict, client_bus),
                                       {"barriers": barriers}))
            launcher.start(world)
            events.put("launch", "world/0", pid=world.pid)
            supervisor.take_appearances()
            control_pub = session.declare_publisher(keys.control(run), congestion_control=BLOCK)
            mission = Mission(scenario, launcher, supervisor, events, t_start, plan,
                              world_restore=last_state,
                              measure_pss=options.measure_pss,
                              resume=lambda k, dead: control_pub.put(encode(Control(
                                  seq=0, command=f"resume {k} {','.join(map(str, sorted(dead)))}"))))
            register_run(run, listen, out_dir, {n: c.pid for n, c in launcher.children.items()})
            progress.wall0 = time.monotonic()
            while not stop.is_set():
                while live:
                    mission.live_requests.append(live.pop(0))
                mission.poll(clock_state["k"])
                progress.k = clock_state["k"]
                progress.update(supervisor.count_present("agent"))
                if world.process.exitcode == 0 or (not world.alive() and "world/0" not in mission.restarts_due
                                                   and scenario.supervision.world == "never"):
                    break
                time.sleep(0.02)
            mission.stopping = True
            progress.k = clock_state["k"]
            progress.update(supervisor.count_present("agent"))
            mission.poll(clock_state["k"])
            alive_at_end = supervisor.count_present("agent")
            timings["peak_memory_mb"] = max(mission.peak_memory_mb, mission.memory_mb())
            if mission.pss_mb is not None:
                timings["agents_pss_mb"] = mission.pss_mb
            for record in mission.summary():
                events.put("fault_summary", record.pop("target"), **record)
            events.put("end", "run", interrupted=interrupted[0], k=clock_state["k"])
            control_pub.put(encode(Control(seq=0, command="stop")))
            launcher.join([c for c in launcher.children.values() if c.role != "recorder"], 5.0)
            launcher.stop_all(timeout_s=5.0, roles=("world", "agent", "radio"))
            control_pub.put(encode(Control(seq=1, command="stop-recorder")))
            launcher.join([recorder], 15.0)
            launcher.stop_all(timeout_s=5.0)
            state_sub.undeclare()
            control_sub.undeclare()
            events.close()
            token_sub.undeclare()
            clock_sub.undeclare()
        timings["wall_s"] = time.monotonic() - progress.wall0
        timings["orchestrator_cpu_s"] = time.process_time() - cpu_start
    finally:
        unregister_run(run)
        progress.close(locals().get("alive_at_end", supervisor.count_present("agent")))
        launcher.stop_all(timeout_s=2.0)
        for s, h in old_handlers.items():
            signal.signal(s, h)
    from commflock.orchestrator.logs.summary import write_outputs  # scipy and the log reader: not before the launch

    summary = write_outputs(scenario, out_dir, run=run, timings=timings, interrupted=interrupted[0])
    return RunResult(run=run, out_dir=out_dir, summary=summary, interrupted=interrupted[0])


def command_started() -> float:
    """``time.monotonic()`` at this process's creation [s] (to the kernel's 10 ms tick).

    A command's launch time then counts what a user waits for: the interpreter starting
    and the imports, not only the launch proper.
    """
    import psutil

    age_s = max(0.0, time.time() - psutil.Process().create_time())
    return time.monotonic() - age_s


#: tries at a free loopback port before giving up (another process may take the one found)
ROUTER_PORT_TRIES = 5


def open_router(listen: tuple[str, ...], extra: tuple[tuple[str, str], ...] = ()) -> tuple[Any, tuple[str, ...]]:
    """The run's router session and the endpoints it listens on (``extra``: further settings).

    With no ``listen`` given it takes a free loopback port. A port found free can be taken
    before the router binds it (by a client's outgoing connection, say: both come from
    the ephemeral range); then another is tried, up to :data:`ROUTER_PORT_TRIES`. Ports
    the user named are never replaced.
    """
    if listen:
        return zenoh.open(zenoh_config(BusConfig(mode="router", listen=listen, extra=extra))), listen
    for _ in range(ROUTER_PORT_TRIES - 1):
        endpoint = (free_loopback_endpoint(),)
        try:
            return zenoh.open(zenoh_config(BusConfig(mode="router", listen=endpoint, extra=extra))), endpoint
        except zenoh.ZError as exc:
            if "Address already in use" not in str(exc):
                raise
    endpoint = (free_loopback_endpoint(),)
    return zenoh.open(zenoh_config(BusConfig(mode="router", listen=endpoint, extra=extra))), endpoint


def _connectable(endpoint: str) -> str:
    """A listen endpoint as clients connect to it (0.0.0.0 becomes loopback)."""
    return endpoint.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


class _EventPublisher:
    """Publishes ``events`` and appends each to ``events.jsonl`` beside the log.

    The file is the orchestrator's own record: it survives a dead recorder, and the
    summary lists faults from it (see orchestrator/logs/summary.py).
    """

    def __init__(self, session: zenoh.Session, run: str, t0: float, out_dir: Path) -> None:
        self.pub = session.declare_publisher(keys.events(run), congestion_control=BLOCK)
        self.t0 = t0
        self.seq = 0
        self.k = 0
        self.file = open(out_dir / "events.jsonl", "w", buffering=1)

    def put(self, kind: str, target: str, **detail: Any) -> None:
        clean = {k: (v if isinstance(v, (bool, str)) or v is None else float(v)) for k, v in detail.items()}
        event = Event(seq=self.seq, wall_s=time.monotonic() - self.t0, k=self.k, kind=kind, target=target,
                      detail=clean)
        self.pub.put(encode(event))
        self.file.write(json.dumps({"wall_ns": time.time_ns(), **event.to_wire()}) + "\n")
        self.seq += 1

    def close(self) -> None:
        self.file.close()
