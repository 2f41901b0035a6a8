"""Running a scenario: open the router, launch the swarm, supervise it, write the outputs.

Order of a run: the orchestrator opens a zenoh session in router mode on a free loopback
port; starts the recorder and waits for its liveliness token (so nothing is published
unrecorded); starts every agent, then the world, which waits for the agents' tokens and
ticks. The orchestrator watches every token, publishes ``events`` (launches, deaths with
their detection delay, faults, the end), shows progress, and when the world has
finished (or on Ctrl-C / SIGTERM) stops the agents, then the recorder, and computes
``summary.json`` and ``trajectories.csv`` from the log itself, so the summary can never
disagree with what was recorded.

Before anything starts, the run holds its output folder (locked, with room kept for the
summary: :mod:`commflock.orchestrator.runtime.out_folder`) and its name among the live
runs (:class:`commflock.orchestrator.runtime.live.LiveRun`); either refused ends the call
with one line and nothing written. A run that cannot go on (a child that exits while it
launches, a restart limit, a full disk) ends at once; every run's ``summary.json`` says
how it ended in ``ended`` (:data:`END_REASONS`), and :attr:`RunResult.exit_status` is 0
only for a run that completed its planned ticks.
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import signal
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

import zenoh

from commflock.bus import keys
from commflock.bus.acl_trace import AclTraceCounter
from commflock.bus.local_links import LocalLinkSpec, link_key
from commflock.bus.messages import (STOP_IDLE_S, Clock, Event, FaultRequest, RejectCounter, Resume, Stop, StopRecorder,
                                    Unresponsive, WorldState, decode_as)
from commflock.bus.proc import raise_open_files, run_cpus
from commflock.bus.publish import SequencedPublishers
from commflock.bus.scenario import Scenario
from commflock.bus.session import (LOW_LATENCY, LOW_LATENCY_MAX_AGENTS, BusConfig, free_loopback_endpoint, low_latency,
                                   default_lease_ms, router_lease_ms, router_limits, zenoh_config)
from commflock.orchestrator.runtime.faults import resolve_faults
from commflock.orchestrator.runtime.launcher import Child, Launcher, warm_up
from commflock.bus.security import merge_settings
from commflock.orchestrator.runtime.credentials import LOCAL_ROLES, RunCredentials
from commflock.orchestrator.runtime.live import LiveRun, RunNameInUse, StateDirError
from commflock.orchestrator.runtime.out_folder import OutputFolder, is_disk_full
from commflock.orchestrator.runtime.router_trace import router_trace
from commflock.orchestrator.runtime.supervisor import Supervisor, describe_exit
from commflock.orchestrator.validation import validate_for_run

__all__ = ["RunOptions", "RunResult", "Run", "run_scenario", "command_started", "open_router", "END_REASONS",
           "EXIT_FAILED", "EXIT_INTERRUPTED"]

#: What ``summary.json``'s ``ended.reason`` may say. Only ``completed`` is a success.
END_REASONS = ("completed", "interrupted", "world exited early", "world died", "restart limit",
               "child failed at launch", "launch timeout", "disk full", "output error")

#: Exit status of a run that ended early (not completed, not interrupted).
EXIT_FAILED = 1
#: Exit status of a run stopped by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130


def _names(names: list[str], shown: int = 5) -> str:
    """``agent/3, agent/7`` or ``agent/3, ... and 12 more``: a list for one line."""
    head = ", ".join(names[:shown])
    return head if len(names) <= shown else f"{head} and {len(names) - shown} more"


def _stalled(missing: list[str], stall_s: float) -> str:
    """The launch timeout's line: who did not come up, and the stall window that ran out [s]."""
    return (f"{_names(missing)} did not come up: no agent came up in the last {stall_s:g} s "
            "([supervision] launch_stall_s; hanging in its start-up?)")


@dataclass(frozen=True)
class RunOptions:
    """How to run: output folder, progress display, bus endpoints."""

    out_dir: Path
    quiet: bool = False
    listen: tuple[str, ...] = ()
    run_name: str | None = None
    launch_timeout_s: float = 120.0
    progress: Callable[[dict], None] | None = None
    remote_agents: tuple[int, ...] = ()
    pin_agents: bool = True
    #: the local agents' links to the router on zenoh's low-latency transport
    #: (:data:`commflock.bus.session.LOW_LATENCY`; runs of more than ``LOW_LATENCY_MAX_AGENTS`` never)
    low_latency_agents: bool = True
    #: ``time.monotonic()`` at the command's start, from which ``launch_s`` counts (None:
    #: from the call of :func:`run_scenario`). ``commflock run`` passes
    #: :func:`command_started`, so its figure includes the interpreter's start and imports.
    started_at: float | None = None
    #: the run's router admits only the run's own logins and enforces who may put what
    #: (:mod:`commflock.orchestrator.runtime.credentials`); False leaves the local bus open,
    #: for measuring what closing it costs
    closed_bus: bool = True
    #: on a closed bus, count what the router's access control refuses
    #: (:mod:`commflock.orchestrator.runtime.router_trace`) into ``summary.json``'s
    #: ``messages.refused_by_acl``; off by default, since zenoh then traces every message
    #: the router judges (bench/README.md, closed_bus.py --compare counting)
    count_acl_refusals: bool = False
    #: the senses and statuses between the world and the local agents on local links
    #: (:mod:`commflock.bus.local_links`); False: on zenoh, for measuring what the links save
    local_links: bool = True
    #: ``(host, port)``: serve the run live in Foxglove from a viewer process
    #: (:mod:`commflock.orchestrator.views.foxglove_live`); None: no live server
    foxglove: tuple[str, int] | None = None


@dataclass
class RunResult:
    """What a run left: its name, folder, summary (``summary["ended"]`` says how it ended)
    and the outputs it could not write (a full disk)."""

    run: str
    out_dir: Path
    summary: dict[str, Any]
    interrupted: bool = False
    not_written: tuple[str, ...] = ()

    @property
    def ended(self) -> dict[str, Any]:
        return self.summary["ended"]

    @property
    def exit_status(self) -> int:
        """0 for a completed run, :data:`EXIT_INTERRUPTED` after a stop signal, else :data:`EXIT_FAILED`."""
        reason = self.ended["reason"]
        return 0 if reason == "completed" else EXIT_INTERRUPTED if reason == "interrupted" else EXIT_FAILED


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


#: The run's processes other than agents that hold a session: world, recorder, radio, viewer.
ROUTER_ROLES = 4
#: Files the orchestrator holds besides its router's sockets (the fork server's socket,
#: the log's and events' files, zenoh's own epoll and event descriptors), with room to spare.
OWN_FILES = 256

#: Agents forked at once that have not yet declared their token. Started all together,
#: a thousand start-ups share the two cores with the fork server and reach the router's
#: handshakes at once: agents were forked at 25-60 a second, slower as more ran, and with
#: the fork server at a higher priority half of them had not come up after 27 s (some
#: refused: "Unable to connect"). A window of 48 keeps the forks ahead of the start-ups and
#: the router's handshakes to a few at a time (bench/README.md, N = 1000).
LAUNCH_WINDOW = 48

#: How often the progress line is refreshed [s].
PROGRESS_PERIOD_S = 0.25


def run_scenario(scenario: Scenario, options: RunOptions) -> RunResult:
    """Run ``scenario`` end to end and write ``log.mcap``, ``summary.json``, ``trajectories.csv``."""
    return Run(scenario, options).execute()


class Run:
    """One run of a scenario, in its phases: open the bus, launch, supervise, stop, write.

    :meth:`execute` calls them in that order; each phase leaves what the next needs on
    the object (the session's endpoints, the children, the supervisor).
    """

    def __init__(self, scenario: Scenario, options: RunOptions) -> None:
        self.t_start = time.monotonic()
        self.cpu_start = time.process_time()  # the orchestrator's CPU, the in-process router's included
        warm_up()  # the fork server starts importing while we prepare
        validate_for_run(scenario, run_name=options.run_name)  # what 'commflock validate' checks, and builds
        self.scenario = scenario
        self.options = options
        self.out_dir = Path(options.out_dir)
        self.run = _run_name(scenario, options.run_name)
        self.scenario_dict = scenario.to_dict()
        self.plan = resolve_faults(scenario)
        self.interrupted = False
        self.alive_at_end: int | None = None
        self.timings: dict[str, Any] = {}
        if options.started_at is not None:
            self.timings["prelaunch_s"] = self.t_start - options.started_at  # interpreter, imports, scenario
        self.rejected = RejectCounter()
        self.last_state_payload: bytes | None = None
        self.launcher = Launcher(self.run, on_exit=lambda child: self.supervisor.on_exit(child))
        self.supervisor = Supervisor(scenario, self.launcher, events=None, t_start=self.t_start, plan=list(self.plan),
                                     world_restore=self.last_state)
        self.progress: _Progress | None = None
        self.live: LiveRun | None = None
        self.listen: tuple[str, ...] = ()  # the router's endpoints, once open
        self.listed_pids: dict[str, int | None] = {}
        self.credentials: RunCredentials | None = None  # the run's logins, on a closed bus
        self.disk_full: str | None = None  # what the orchestrator itself could not write, if its disk filled
        self.launched = False  # every process up, the world's token included
        self.ending: tuple[str, str | None] = ("completed", None)

    def execute(self) -> RunResult:
        """All the phases; the outputs are written even after a Ctrl-C or SIGTERM.

        Raises
        ------
        OutputInUse, OutputNotWritable, RunNameInUse, StateDirError
            Before anything started or was written.
        """
        with contextlib.ExitStack() as claims:
            self.live = self._claim_name()
            claims.push(self.live.__exit__)
            out = claims.enter_context(OutputFolder(self.out_dir, self.run))
            self._execute()
            out.free_reserve()
            return self.write_outputs()

    def _claim_name(self) -> LiveRun:
        """This run's name among the live runs, held (entered); a generated name that is
        taken is drawn again, a name the user gave is refused."""
        for _ in range(8):
            try:
                return LiveRun(self.run).__enter__()
            except RunNameInUse:
                if self.options.run_name:
                    raise
                self.run = _run_name(self.scenario, None)
        raise RunNameInUse(self.run, {})

    def _execute(self) -> None:
        self.launcher.run = self.run  # perhaps drawn again by _claim_name
        self.progress = _Progress(self.scenario, self.options.quiet)
        old_handlers = {s: signal.signal(s, self._on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            with self.open_bus() as bus:
                self.launch(bus)
                with self.supervisor.pss:
                    self.supervise()
                self.stop(bus)
            self.timings["wall_s"] = time.monotonic() - self.progress.wall0
            self.timings["orchestrator_cpu_s"] = time.process_time() - self.cpu_start
        finally:
            self.progress.close(self.alive_at_end if self.alive_at_end is not None
                                else self.supervisor.count_present("agent"))
            self.launcher.stop_all(timeout_s=2.0)
            for s, h in old_handlers.items():
                signal.signal(s, h)

    def _on_signal(self, signum: int, frame: object) -> None:
        self.interrupted = True
        self.supervisor.request_stop()

    def _list_pids(self, *, force: bool = False) -> None:
        """Keep ``commflock ps`` true: the current pid of every process (None: not running)."""
        pids = {name: child.process.pid if child.alive() else None  # type: ignore[union-attr]
                for name, child in self.launcher.children.items()}
        if self.live is not None and (force or pids != self.listed_pids):
            self.listed_pids = pids
            try:
                self.live.publish(self.listen, self.out_dir, pids,
                                  credentials=self.credentials.folder if self.credentials else None)
            except StateDirError as exc:  # checked before the launch; the run matters more than its listing
                print(f"commflock: warning: {exc}; 'commflock ps' shows an older list", file=sys.stderr, flush=True)

    def _on_events_error(self, exc: OSError, path: Path) -> None:
        """``events.jsonl`` could not be written: a full disk ends the run."""
        self.disk_full = f"{path}: {exc.strerror or exc}"
        reason = "disk full" if is_disk_full(exc) else "output error"
        self.supervisor.fail(reason, f"{path}: {exc.strerror or exc}")

    # -- phase 1: the bus ---------------------------------------------------------------
    @contextlib.contextmanager
    def open_bus(self) -> Iterator["_Bus"]:
        """The run's router and everything the orchestrator declares on it, undeclared on exit."""
        fast_agents = self.options.low_latency_agents and self.scenario.agent_count <= LOW_LATENCY_MAX_AGENTS
        run = self.run
        agent_ids = range(self.scenario.agent_count)
        # Remote agents join through sites whose security `commflock router` sets up (TLS,
        # logins, access control: docs/security.md), so their run's router stays open to them.
        closed = self.options.closed_bus and not self.options.remote_agents
        credentials = RunCredentials.create(run, agent_ids) if closed else None
        # every process of the run is one session (and socket) of its router
        clients = self.scenario.agent_count + ROUTER_ROLES
        router_extra = merge_settings(router_limits(clients), LOW_LATENCY if fast_agents else (),
                                      credentials.router_settings(run, agent_ids) if credentials else ())
        acl = AclTraceCounter(run) if credentials and self.options.count_acl_refusals else None
        counting = router_trace().counting(acl) if acl else contextlib.nullcontext()
        counting.__enter__()  # before the router opens: its first line says the trace is live
        try:
            raise_open_files(2 * clients + OWN_FILES)
            session, listen = open_router(self.options.listen, router_extra, router_lease_ms(fast_agents))
        except BaseException:
            counting.__exit__(None, None, None)
            if credentials:
                credentials.remove()
            raise
        client_bus = BusConfig(mode="client", connect=tuple(_connectable(e) for e in listen))
        self.timings["agent_transport"] = "low-latency" if fast_agents else "ordinary"
        self.timings["bus"] = "closed" if credentials else "open"
        with session, contextlib.ExitStack() as stack:
            if credentials:
                stack.callback(credentials.remove)
            stack.callback(self._acl_counted, acl)  # after every process of the run has stopped
            stack.push(counting)
            self.credentials = credentials
            publishers = stack.enter_context(SequencedPublishers(session))
            publishers.declare(keys.events(run), keys.control_stop(run), keys.control_stop_recorder(run),
                               keys.control_resume(run))
            events = _EventPublisher(publishers, run, self.t_start, self.out_dir, on_error=self._on_events_error)
            self.supervisor.events = events
            stack.callback(events.close)
            stack.enter_context(session.liveliness().declare_subscriber(keys.alive_all(run), self.supervisor.on_token,
                                                                        history=True))
            stack.enter_context(session.declare_subscriber(keys.clock(run), self._on_clock))
            stack.enter_context(session.declare_subscriber(keys.world_state(run), self._on_state))
            stack.enter_context(session.declare_subscriber(keys.operator_fault(run), self._on_fault_request))
            stack.enter_context(session.declare_subscriber(keys.unresponsive(run), self._on_unresponsive))
            self.supervisor.resume = lambda k, dead, back: publishers.put(
                keys.control_resume(run), Resume, k=k, dead=tuple(sorted(dead)), back=tuple(sorted(back)))
            self.listen = listen
            self._list_pids(force=True)  # the endpoints (and logins) at once: live commands reach a launching run
            local = None
            if self.options.local_links:
                # a folder only this user may enter (mkdtemp: 0700), removed with the run
                folder = stack.enter_context(tempfile.TemporaryDirectory(prefix="commflock-links-"))
                local = LocalLinkSpec(os.path.join(folder, "world.sock"), secrets.token_bytes(32))
            self.timings["local_links"] = local is not None
            yield _Bus(listen, client_bus, low_latency(client_bus) if fast_agents else client_bus, events,
                       publishers, credentials, local)

    def _acl_counted(self, acl: AclTraceCounter | None) -> None:
        """``messages.refused_by_acl``: the counts, or None if not counted (open bus, opted
        out, or zenoh's tracing was set up by someone else in this process)."""
        self.timings["refused_by_acl"] = acl.summary() if acl is not None and acl.live else None

    def _on_clock(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_as(sample.payload.to_bytes(), Clock)
        except Exception as exc:  # counted, never raised on zenoh's thread
            self.rejected.reject(exc)
            return
        self.supervisor.events.k = msg.k
        self.supervisor.on_clock(msg.k)

    def _on_unresponsive(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_as(sample.payload.to_bytes(), Unresponsive)
        except Exception as exc:  # counted, never raised on zenoh's thread
            self.rejected.reject(exc)
            return
        self.supervisor.world_verdict([f"agent/{i}" for i in msg.frozen], [f"agent/{i}" for i in msg.back])

    def _on_state(self, sample: zenoh.Sample) -> None:
        self.last_state_payload = sample.payload.to_bytes()  # decoded only if the world dies

    def last_state(self) -> dict | None:
        """The world's last published state, to restart it from (None: none yet)."""
        if self.last_state_payload is None:
            return None
        try:
            return decode_as(self.last_state_payload, WorldState).to_wire()
        except Exception as exc:
            self.rejected.reject(exc)
            return None

    def _on_fault_request(self, sample: zenoh.Sample) -> None:
        """The operator's live fault (``commflock kill ...``): applied at the supervisor's next step."""
        msg = self.rejected.decode(sample.payload.to_bytes(), FaultRequest)
        if msg is not None:
            self.supervisor.request_fault(msg.action, msg.target)

    # -- phase 2: launch ----------------------------------------------------------------
    def launch(self, bus: "_Bus") -> None:
        """Recorder, agents and radio; once their tokens are up, the world; once its token is up, done.

        Any child that exits meanwhile ends the run (:meth:`Supervisor.on_exit`), as does
        a stop; then nothing more is started.
        """
        self.launched = self._launch(bus)
        with self.supervisor.cond:
            self.supervisor.launching = False
        self._list_pids()

    def _launch(self, bus: "_Bus") -> bool:
        scenario, options, run, launcher = self.scenario, self.options, self.run, self.launcher
        supervisor = self.supervisor
        recorder = launcher.add(Child("recorder", 0, "commflock.orchestrator.runtime.recorder:main",
                                      (run, str(self.out_dir / "log.mcap"), bus.config("recorder")),
                                      {"dt_s": scenario.dt_s,
                                       "metadata": {"scenario": scenario.name, "seed": scenario.seed,
                                                    "run": run, "mode": scenario.mode,
                                                    "scenario_json": json.dumps(self.scenario_dict)}}))
        launcher.start(recorder)
        if options.foxglove is not None:  # a subscriber only: it joins no barrier and holds no token
            host, port = options.foxglove
            launcher.start(launcher.add(Child("viewer", 0, "commflock.orchestrator.views.foxglove_live:main",
                                              (run, self.scenario_dict, bus.config("viewer")),
                                              {"host": host, "port": port})))
        agents = []
        cpus = run_cpus() if options.pin_agents else []
        stall_s = scenario.supervision.launch_stall_s
        for i in range(scenario.agent_count):
            if supervisor.ending():
                return False
            if i in options.remote_agents:
                continue  # joins from elsewhere with 'commflock agent'
            if not supervisor.wait_starting_below("agent", len(agents), LAUNCH_WINDOW, stall_s):
                supervisor.fail("launch timeout", _stalled([c.name for c in agents if not supervisor.present(c.name)],
                                                           stall_s))
                return False
            # Round-robin over our CPUs (commflock.bus.proc.pin_to_cpu says why); a restart keeps it.
            pin = {"cpu": cpus[len(agents) % len(cpus)]} if len(cpus) > 1 else {}
            child = launcher.add(Child("agent", i, "commflock.agents.process:main",
                                       (run, i, self.scenario_dict, bus.config("agent", i)),
                                       {**pin, **bus.local_for(i)}))
            launcher.start(child)
            agents.append(child)
        if scenario.radio.enabled and not supervisor.ending():
            launcher.start(launcher.add(Child("radio", 0, "commflock.radio.process:main",
                                              (run, self.scenario_dict, bus.config("radio")))))
        for child in launcher.children.values():
            child.pid  # the fork server's answer (a failed fork ends the run through on_exit)
        self.timings["spawn_s"] = time.monotonic() - self.t_start  # every process forked
        self._list_pids()
        if options.remote_agents and not options.quiet:
            print(f"run {run}: waiting for remote agents {list(options.remote_agents)} on "
                  f"{', '.join(bus.listen)}", file=sys.stderr, flush=True)
        # The recorder comes up while the agents do; the world, which publishes first,
        # starts only when both are there, so nothing goes out unrecorded.
        if not self._wait_up(["recorder/0"]):
            return False
        missing = supervisor.wait_launched([c.name for c in agents], options.launch_timeout_s, stall_s)
        if missing:
            supervisor.fail("launch timeout", _stalled(missing, stall_s))
        # a remote agent that never joins is braked by the world: its site may be late or gone
        supervisor.wait_present([f"agent/{i}" for i in options.remote_agents], options.launch_timeout_s)
        if supervisor.ending():
            return False
        self.timings["launch_s"] = time.monotonic() - (self.t_start if options.started_at is None
                                                       else options.started_at)
        bus.events.put("launch", "recorder/0", pid=recorder.pid)
        for child in agents:
            bus.events.put("launch", child.name, pid=child.pid)
        if scenario.radio.enabled:
            if not self._wait_up(["radio/0"]):
                return False
            bus.events.put("launch", "radio/0", pid=launcher.children["radio/0"].pid)
        barriers = tuple(sorted({f.tick for f in self.plan})) if scenario.mode == "lockstep" else ()
        linked = {} if bus.local is None else {
            "local": bus.local,
            "local_agents": tuple(i for i in range(scenario.agent_count) if i not in options.remote_agents)}
        world = launcher.add(Child("world", 0, "commflock.world.process:main", (run, self.scenario_dict, bus.config("world")),
                                   {"barriers": barriers, **linked}))
        launcher.start(world)
        bus.events.put("launch", "world/0", pid=world.pid)
        return self._wait_up(["world/0"])

    def _wait_up(self, names: list[str]) -> bool:
        """Wait for the tokens of ``names``; False if the run is ending (a timeout ends it)."""
        if self.supervisor.wait_present(names, self.options.launch_timeout_s):
            return True
        self.supervisor.fail("launch timeout", f"{', '.join(names)} did not come up in "
                                               f"{self.options.launch_timeout_s:g} s")
        return False

    # -- phase 3: supervise -------------------------------------------------------------
    def supervise(self) -> None:
        """Until the world has finished (or died for good) or a stop was asked for."""
        self.progress.wall0 = time.monotonic()
        refresh = None if self.options.quiet else PROGRESS_PERIOD_S
        while not self.supervisor.finished():
            self.supervisor.step(refresh)
            self.progress.k = self.supervisor.k
            self.progress.update(self.supervisor.count_present("agent"))
            self._list_pids()

    # -- phase 4: stop ------------------------------------------------------------------
    def stop(self, bus: "_Bus") -> None:
        """Report what is pending, stop the swarm, then the recorder, which closes the log."""
        supervisor, launcher = self.supervisor, self.launcher
        self.progress.k = supervisor.k
        self.progress.update(supervisor.count_present("agent"))
        supervisor.settle()
        self.alive_at_end = supervisor.count_present("agent")
        self.timings["rss_sum_mb"] = max(supervisor.peak_rss_sum_mb, supervisor.rss_sum_mb())
        if supervisor.pss.agents_mb is None:  # it ended before its half-way sample: take it now
            supervisor.pss.sample(agents=True)
        self.timings["peak_memory_mb"] = supervisor.pss.peak_mb
        self.timings["agents_pss_mb"] = supervisor.pss.agents_mb
        for record in supervisor.summary():
            bus.events.put("fault_summary", record.pop("target"), **record)
        self.ending = self._how_it_ended()
        bus.events.put("end", "run", interrupted=self.interrupted, k=supervisor.k, reason=self.ending[0],
                       detail=self.ending[1])
        if self.launched:
            bus.publishers.put(keys.control_stop(self.run), Stop)
            launcher.join([c for c in launcher.children.values() if c.role not in ("recorder", "viewer")], 5.0)
            launcher.stop_all(timeout_s=5.0, roles=("world", "agent", "radio"))
        else:  # some may not listen to 'stop' yet: SIGTERM, which each turns into a clean exit
            launcher.stop_all(timeout_s=2.0, roles=("world", "agent", "radio"))
        if self.launched or supervisor.present("recorder/0"):
            bus.publishers.put(keys.control_stop_recorder(self.run), StopRecorder, stats_due=self._stats_due())
            launcher.join([launcher.children["recorder/0"]], 15.0)
        launcher.stop_all(timeout_s=5.0)

    def _stats_due(self) -> tuple[tuple[str, int], ...] | None:
        """The processes whose stats end what the log must hold: each that stopped cleanly,
        with its pid (:class:`StopRecorder`); None with agents on other hosts, which are
        not ours to see stop.

        A process that died otherwise sends no stats: what it sent before has had
        :data:`~commflock.bus.messages.STOP_IDLE_S` since its death to reach the recorder
        (the wait the recorder makes when it is told nothing).
        """
        if self.options.remote_agents:
            return None
        due, died_at = [], None
        for child in self.launcher.children.values():
            process = child.process
            if child.role in ("recorder", "viewer") or process is None or process.pid is None:
                continue
            if process.exitcode == 0:
                due.append((child.name, process.pid))
            elif process.exited_at is not None:
                died_at = process.exited_at if died_at is None else max(died_at, process.exited_at)
        if died_at is not None:
            time.sleep(max(0.0, died_at + STOP_IDLE_S - time.monotonic()))
        return tuple(due)

    def _how_it_ended(self) -> tuple[str, str | None]:
        """(reason, one line or None) for ``summary.json``'s ``ended``."""
        supervisor, k, planned = self.supervisor, self.supervisor.k, self.scenario.ticks
        if supervisor.failure is not None:
            return supervisor.failure.reason, supervisor.failure.detail
        if self.interrupted:
            return "interrupted", f"stopped by a signal at tick {k} of {planned}"
        if self.disk_full is not None:
            return "disk full", self.disk_full
        if k >= planned:
            return "completed", None
        world = self.launcher.children.get("world/0")
        exitcode = world.process.exitcode if world is not None and world.process is not None else None
        if exitcode == 0:
            return "world exited early", f"world/0 exited with status 0 at tick {k} of {planned}"
        return "world died", (f"world/0 {describe_exit(exitcode)} at tick {k} of {planned} and its restart "
                              f"policy is '{self.scenario.supervision.world}'")

    # -- phase 5: outputs ---------------------------------------------------------------
    def write_outputs(self) -> RunResult:
        """``summary.json`` and ``trajectories.csv``, computed from the log itself."""
        from commflock.orchestrator.logs.summary import write_outputs  # scipy and the log reader: not before the launch

        summary, not_written = write_outputs(self.scenario, self.out_dir, run=self.run, timings=self.timings,
                                             interrupted=self.interrupted, ended=self._ended)
        return RunResult(run=self.run, out_dir=self.out_dir, summary=summary, interrupted=self.interrupted,
                         not_written=not_written)

    def _ended(self, ticks_logged: int) -> dict[str, Any]:
        """``ended``: the reason, and the ticks done (the clock's count or the log's, the
        larger: the world's last clock may reach the orchestrator after its exit does)."""
        reason, detail = self.ending
        done, planned = max(self.supervisor.k, ticks_logged), self.scenario.ticks
        if reason == "world exited early" and done >= planned:
            reason, detail = "completed", None
        return {"reason": reason, "detail": detail, "ticks_done": done, "ticks_planned": planned}


@dataclass(frozen=True)
class _Bus:
    """What opening the bus gives the later phases."""

    listen: tuple[str, ...]
    client: BusConfig  # how the recorder, world and radio connect
    agents: BusConfig  # how the local agents connect (perhaps on the low-latency transport)
    events: "_EventPublisher"
    publishers: SequencedPublishers  # the orchestrator's: events and control actions
    credentials: RunCredentials | None  # None: an open bus
    local: LocalLinkSpec | None = None  # the world's local-link socket and the run's secret (None: no links)

    def local_for(self, agent_id: int) -> dict[str, Any]:
        """The kwargs that link agent ``agent_id`` (its own key only), or none."""
        if self.local is None:
            return {}
        return {"local": LocalLinkSpec(self.local.path, link_key(self.local.secret, agent_id))}

    def config(self, role: str, ident: int = 0) -> BusConfig:
        """How process ``role/ident`` joins the bus: its transport and, on a closed bus, its login."""
        bus = self.agents if role == "agent" else self.client
        if self.credentials is None:
            return bus
        identity = LOCAL_ROLES.agent(ident) if role == "agent" else getattr(LOCAL_ROLES, role)
        return self.credentials.client(bus, identity)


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


def open_router(listen: tuple[str, ...], extra: tuple[tuple[str, str], ...] = (),
                lease_ms: int | None = None) -> tuple[Any, tuple[str, ...]]:
    """The run's router session and the endpoints it listens on (``extra``: further settings;
    ``lease_ms``: the lease it declares to its clients, by default the session default).

    With no ``listen`` given it takes a free loopback port. A port found free can be taken
    before the router binds it (by a client's outgoing connection, say: both come from
    the ephemeral range); then another is tried, up to :data:`ROUTER_PORT_TRIES`. Ports
    the user named are never replaced.
    """
    def config(endpoints: tuple[str, ...]) -> zenoh.Config:
        return zenoh_config(BusConfig(mode="router", listen=endpoints, extra=extra,
                                      lease_ms=default_lease_ms() if lease_ms is None else lease_ms))

    if listen:
        return zenoh.open(config(listen)), listen
    for _ in range(ROUTER_PORT_TRIES - 1):
        endpoint = (free_loopback_endpoint(),)
        try:
            return zenoh.open(config(endpoint)), endpoint
        except zenoh.ZError as exc:
            if "Address already in use" not in str(exc):
                raise
    endpoint = (free_loopback_endpoint(),)
    return zenoh.open(config(endpoint)), endpoint


def _connectable(endpoint: str) -> str:
    """A listen endpoint as clients connect to it (0.0.0.0 becomes loopback)."""
    return endpoint.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]")


class _EventPublisher:
    """Publishes ``events`` and appends each to ``events.jsonl`` beside the log.

    The file is the orchestrator's own record: it survives a dead recorder, and the
    summary lists faults from it (see orchestrator/logs/summary.py). A write that fails
    (a full disk) is reported once to ``on_error`` and the file is written no more; the
    events still go out on the bus.
    """

    def __init__(self, publishers: SequencedPublishers, run: str, t0: float, out_dir: Path,
                 on_error: Callable[[OSError, Path], None]) -> None:
        self.publishers = publishers
        self.key = keys.events(run)
        self.t0 = t0
        self.k = 0
        self.path = out_dir / "events.jsonl"
        self.on_error = on_error
        self.file: Any = open(self.path, "w", buffering=1)

    def put(self, kind: str, target: str, **detail: Any) -> None:
        clean = {k: (v if isinstance(v, (bool, str)) or v is None else float(v)) for k, v in detail.items()}
        fields = dict(wall_s=time.monotonic() - self.t0, k=self.k, kind=kind, target=target, detail=clean)
        seq = self.publishers.put(self.key, Event, **fields)
        if self.file is not None:
            try:
                self.file.write(json.dumps({"wall_ns": time.time_ns(), **Event(seq=seq, **fields).to_wire()}) + "\n")
            except OSError as exc:
                self._drop_file()
                self.on_error(exc, self.path)

    def _drop_file(self) -> None:
        try:
            self.file.close()
        except OSError:
            pass
        self.file = None

    def close(self) -> None:
        if self.file is not None:
            self._drop_file()
