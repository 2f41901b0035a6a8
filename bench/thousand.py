"""N = 1000 robot processes: every criterion of a thousand-robot run, checked and printed.

One open-field run (``scale.py``'s field, flocking, lock-step, dt = 0.1 s) of N agents,
timed from this process's creation as ``commflock run`` is. While it runs, a thread of
this process samples every ``--sample`` seconds how many agent tokens are present (the
spawn curve: agents alive against the time since the command started) and guards the
machine's memory: past ``--memory-limit-gb`` in use it stops the run as Ctrl-C does, and
kills the fork server (so every child) 30 s later if the run has not ended. After the run
it prints, each against its target:

- all agents alive within 30 s of the command's start (``launch_s``: until every token
  is present), and the alive-by-time curve;
- the steady lock-step RTF >= 0.2, over the ticks from ``--skip`` to the last, from the
  recorder's receive times of ``world/state`` (``(k_last - k_first) dt / wall``);
- total PSS <= 12 GB: the run's processes (``peak_memory_mb``) plus the orchestrator and
  its fork server, read once half-way through;
- 0 contacts, 0 deadline misses, 0 losses (in transport or in the recorder, and a log read
  to its end), and no process of the run left once it returned.

    python bench/thousand.py --agents 1000 --duration 12
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from commflock.bus.log import read_log
from commflock.bus.messages import MessageError, WorldState, decode_as
from commflock.orchestrator.runtime.forkserver import shared_server
from commflock.orchestrator.runtime.run import Run, RunOptions, command_started

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402  (bench/ is not a package)

#: the targets of a thousand-robot run on the two-core machine (bench/README.md)
ALIVE_WITHIN_S, MIN_RTF, MAX_PSS_MB = 30.0, 0.2, 12_000.0


def mem_used_gb() -> float:
    """The machine's memory in use [GB]: MemTotal less MemAvailable."""
    info = {line.split(":")[0]: int(line.split()[1]) for line in open("/proc/meminfo")}
    return (info["MemTotal"] - info["MemAvailable"]) / 2**20


def pss_mb(pid: int) -> float:
    """A process's proportional set size [MB] (0 if it is gone)."""
    try:
        for line in open(f"/proc/{pid}/smaps_rollup"):
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def run_processes(run: str) -> list[int]:
    """Pids whose title names the run (``commflock <role> <id> run=<run>``)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                cmdline = open(f"/proc/{entry}/cmdline", "rb").read()
            except OSError:
                continue
            if f"run={run}".encode() in cmdline:
                found.append(int(entry))
    return found


def cpu_by_role(run: str) -> dict[str, float]:
    """CPU time [s] used so far by the run's processes, summed by role, and by this one
    (the orchestrator, with the router it hosts)."""
    tick = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}

    def used(pid: int | str) -> float:
        fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / tick

    for pid in run_processes(run):
        try:
            role = open(f"/proc/{pid}/cmdline", "rb").read().split()[1].decode()
            out[role] = out.get(role, 0.0) + used(pid)
        except (OSError, IndexError, UnicodeDecodeError):
            continue
    out["orchestrator"] = used(os.getpid())
    return out


class Watcher(threading.Thread):
    """Samples the agents present and the memory in use; stops the run past the limit."""

    def __init__(self, run: Run, started_at: float, period_s: float, limit_gb: float, skip: int) -> None:
        super().__init__(name="thousand-watcher", daemon=True)
        self.swarm, self.started_at, self.period_s, self.limit_gb = run, started_at, period_s, limit_gb
        self.window = (skip, max(skip + 1, run.scenario.ticks - 5))  # ticks between the two CPU readings
        self.cpu_at: dict[int, tuple[int, dict[str, float]]] = {}  # window end: (tick read, CPU by role)
        self.curve: list[tuple[float, int]] = []
        self.peak_used_gb = 0.0
        self.own_pss_mb: float | None = None  # orchestrator + fork server, half-way
        self.tripped = False
        self.done = threading.Event()

    def run(self) -> None:  # noqa: D102 (threading's entry point)
        tripped_at = None
        half = self.swarm.scenario.ticks // 2
        while not self.done.wait(self.period_s):
            now = time.monotonic() - self.started_at
            self.curve.append((now, self.swarm.supervisor.count_present("agent")))
            used = mem_used_gb()
            self.peak_used_gb = max(self.peak_used_gb, used)
            k = self.swarm.supervisor.k
            for edge in self.window:
                if edge not in self.cpu_at and k >= edge:
                    self.cpu_at[edge] = (k, cpu_by_role(self.swarm.run))
            if self.own_pss_mb is None and k >= half > 0:
                self.own_pss_mb = pss_mb(os.getpid()) + pss_mb(shared_server().pid)
            if used > self.limit_gb and tripped_at is None:
                print(f"memory guard: {used:.1f} GB in use > {self.limit_gb:g} GB: stopping the run", flush=True)
                self.tripped, tripped_at = True, time.monotonic()
                os.kill(os.getpid(), signal.SIGINT)
            if tripped_at is not None and time.monotonic() - tripped_at > 30.0:
                print("memory guard: the run did not stop in 30 s: killing the fork server", flush=True)
                os.kill(shared_server().pid, signal.SIGKILL)
                tripped_at = float("inf")


def steady_rtf(log_path: Path, dt_s: float, skip: int) -> tuple[float, int, int, list[float]]:
    """RTF over the ticks from ``skip`` to the last, from the recorder's receive times.

    Returns (RTF, first tick, last tick, each tick's wall time [s] in that window).
    """
    times: dict[int, int] = {}
    for rec in read_log(log_path).iter_messages("commflock/*/world/state"):
        try:
            times.setdefault(decode_as(rec.payload, WorldState).k, rec.log_time_ns)
        except MessageError:
            continue
    ks = sorted(k for k in times if k >= skip)
    if len(ks) < 2:
        return float("nan"), -1, -1, []
    wall_s = (times[ks[-1]] - times[ks[0]]) / 1e9
    ticks = [(times[b] - times[a]) / 1e9 for a, b in zip(ks, ks[1:])]
    return (ks[-1] - ks[0]) * dt_s / wall_s, ks[0], ks[-1], ticks


def _s(value: float | None) -> str:
    """A time [s] to two decimals, or ``None``."""
    return "None" if value is None else f"{value:.2f}"


def main() -> None:
    started_at = command_started()
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=12.0, help="simulated seconds (dt 0.1 s: 10 ticks each)")
    parser.add_argument("--behavior", default="flocking")
    parser.add_argument("--skip", type=int, default=10, help="ticks left out of the steady RTF (tick 0 is start-up)")
    parser.add_argument("--sample", type=float, default=0.5, help="period of the alive count and the memory guard [s]")
    parser.add_argument("--memory-limit-gb", type=float, default=18.0)
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a new temporary one)")
    args = parser.parse_args()
    if args.agents < 1 or args.duration <= 0 or args.skip < 0:
        parser.error("--agents must be >= 1, --duration > 0 and --skip >= 0")
    out = args.out or Path(tempfile.mkdtemp(prefix=f"thousand-{args.agents}-"))
    scenario = open_field(args.agents, args.behavior, args.duration, seed=0)
    run = Run(scenario, RunOptions(out_dir=out, quiet=True, started_at=started_at))
    watcher = Watcher(run, started_at, args.sample, args.memory_limit_gb, args.skip)
    watcher.start()
    try:
        result = run.execute()
    finally:
        watcher.done.set()
        watcher.join()
    shared_server().close()  # the fork server is this process's, not the run's: end it too
    s = result.summary
    left = run_processes(result.run)
    rtf, k_first, k_last, ticks = steady_rtf(out / "log.mcap", scenario.dt_s, args.skip)
    n = args.agents
    alive_at = next((t for t, count in watcher.curve if count >= n), None)
    launch_s = s.get("launch_s")
    run_pss = s.get("peak_memory_mb") or float("nan")
    total_pss = run_pss + (watcher.own_pss_mb or 0.0)
    contacts = s["collisions"]["agent_agent"] + s["collisions"]["agent_obstacle"]
    msgs = s["messages"]
    losses = msgs["lost_in_transport"] + msgs["lost_in_recorder"]
    log_whole = not s["log"]["truncated"] and not s["log"]["problem"]
    ticks_sorted = sorted(ticks)

    def mark(ok: bool) -> str:
        return "ok  " if ok else "FAIL"

    print(f"N = {n} {args.behavior}, lock-step, dt {scenario.dt_s} s, {scenario.ticks} ticks; out {out}")
    print(f"ended: {s['ended']['reason']} ({s['ended']['ticks_done']}/{s['ended']['ticks_planned']} ticks)"
          + (" [memory guard tripped]" if watcher.tripped else ""))
    rising = [(t, c) for t, c in watcher.curve if alive_at is None or t < alive_at]
    print("alive by time since the command's start [s: agents]: "
          + "  ".join(f"{t:.1f}:{c}" for t, c in rising[::max(1, int(2.0 / args.sample))])
          + (f"  {alive_at:.1f}:{n}" if alive_at is not None else ""))
    print(f"{mark(launch_s is not None and launch_s <= ALIVE_WITHIN_S)} all {n} alive at {_s(launch_s)} s "
          f"(<= {ALIVE_WITHIN_S:g}; prelaunch {_s(s.get('prelaunch_s'))}, spawn {_s(s.get('spawn_s'))})")
    print(f"{mark(rtf >= MIN_RTF)} steady RTF {rtf:.3f} over ticks {k_first}..{k_last} (>= {MIN_RTF}); tick wall "
          f"median {1e3 * ticks_sorted[len(ticks_sorted) // 2] if ticks else float('nan'):.0f} ms, max "
          f"{1e3 * max(ticks, default=float('nan')):.0f} ms; whole run's RTF {s['real_time_factor'] or float('nan'):.3f}")
    print(f"{mark(total_pss <= MAX_PSS_MB)} total PSS {total_pss:.0f} MB (<= {MAX_PSS_MB:g}): run's processes "
          f"{run_pss:.0f}, orchestrator + fork server {watcher.own_pss_mb or float('nan'):.0f}; agents {s.get('agents_pss_mb') or float('nan'):.0f}; machine's "
          f"peak in use {watcher.peak_used_gb:.1f} GB")
    print(f"{mark(contacts == 0)} contacts {contacts}")
    print(f"{mark(s['deadline_misses'] == 0)} deadline misses {s['deadline_misses']}; alive at end "
          f"{s['agents']['alive_at_end']}/{n}")
    print(f"{mark(losses == 0 and log_whole)} losses {losses} (transport {msgs['lost_in_transport']}, recorder "
          f"{msgs['lost_in_recorder']}); log whole {log_whole}; {msgs['count']} messages")
    print(f"{mark(not left)} processes of the run left: {len(left)} {left[:10]}")
    if len(watcher.cpu_at) == 2:
        (k0, cpu0), (k1, cpu1) = (watcher.cpu_at[e] for e in watcher.window)
        per_tick = {role: 1e3 * (cpu1[role] - cpu0.get(role, 0.0)) / max(1, k1 - k0) for role in sorted(cpu1)}
        total = sum(per_tick.values())
        print(f"CPU per tick [ms] over ticks {k0}..{k1} (from /proc): "
              + ", ".join(f"{role} {v:.1f}" for role, v in per_tick.items())
              + f"; all {total:.0f} ({total / n:.2f} per agent): RTF {scenario.dt_s / (total / 2e3):.3f} "
              f"if the run had both cores to itself")


if __name__ == "__main__":
    main()
