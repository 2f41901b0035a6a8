"""Where a lock-step round's time goes: CPU per tick by process, thread and code.

Runs commflock's ``hold`` open field (bench/scale.py's, nothing computed: the messaging
floor) in this process, so this process is the orchestrator and hosts the run's zenoh
router. Once every agent is up and the run has ticked ``--settle`` seconds, it reads every
thread of every process of the run from ``/proc/<pid>/task/<tid>/`` (CPU time, voluntary
and involuntary context switches), waits ``--window`` seconds and reads them again;
the ticks in between come from the log's ``world/state`` receipt times. Per tick it prints:

- CPU [ms] by process kind (agents summed) and, inside each, by thread: ``main`` (the
  Python main thread), zenoh's runtime threads ``rx`` (reading sockets, and running the
  Python callbacks of the samples they read), ``tx``, ``net``, ``app``, ``acc``, and other
  Python threads;
- context switches per agent and tick, by thread (each wake-up of a thread is one);
- with ``--perf``: ``perf record -a`` over the same window, the samples of the run's
  processes split by the code they were in (the Python interpreter, zenoh's Rust library,
  the kernel, libc, msgspec, others), as ms of CPU per tick;
- messages per tick by kind from the log, and the router's deliveries per tick (each put
  goes publisher -> router, then router -> every session subscribed to its key).

    python bench/round_time.py --sizes 20 100 --repeats 3 --perf
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402

from commflock.bus.log import read_log  # noqa: E402
from commflock.orchestrator.runtime.run import RunOptions, run_scenario  # noqa: E402

PERF_HZ = 499
ROLES = ("agent", "world", "recorder", "orchestrator", "forkserver", "other")
THREADS = ("main", "rx", "tx", "net", "app", "acc", "py-other")
CODE = ("python", "zenoh", "kernel", "libc", "msgspec", "other")


def _descendants(root: int) -> list[int]:
    """``root`` and every process below it."""
    children: dict[int, list[int]] = defaultdict(list)
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        children[ppid].append(int(entry))
    out, todo = [], [root]
    while todo:
        pid = todo.pop()
        out.append(pid)
        todo.extend(children.get(pid, ()))
    return out


def _role(pid: int) -> str:
    """The process kind from its title (``commflock agent 7 run=...``)."""
    if pid == os.getpid():
        return "orchestrator"
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            words = f.read().replace(b"\0", b" ").decode(errors="replace").split()
    except OSError:
        return "other"
    if len(words) >= 2 and words[0] == "commflock" and words[1] in ROLES:
        return words[1]
    if "forkserver" in " ".join(words):
        return "forkserver"
    return "other"


def _thread_kind(pid: int, tid: int, comm: str) -> str:
    if tid == pid:
        return "main"
    m = re.match(r"(rx|tx|net|app|acc)-\d+$", comm)
    return m.group(1) if m else "py-other"


def snapshot(pids: list[int], skip_tids: set[int]) -> dict[tuple[int, int], tuple[str, str, float, int, int]]:
    """Per (pid, tid): role, thread kind, CPU seconds, voluntary and involuntary switches."""
    out = {}
    for pid in pids:
        role = _role(pid)
        try:
            tids = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
        except OSError:
            continue
        for tid in tids:
            if tid in skip_tids:
                continue
            base = f"/proc/{pid}/task/{tid}"
            try:
                with open(f"{base}/comm") as f:
                    comm = f.read().strip()
                with open(f"{base}/schedstat") as f:
                    cpu = int(f.read().split()[0]) / 1e9  # time on a CPU [ns]; /stat counts 10 ms ticks
                with open(f"{base}/status") as f:
                    status = f.read()
            except OSError:
                continue
            vol = int(re.search(r"voluntary_ctxt_switches:\s+(\d+)", status).group(1))
            invol = int(re.search(r"nonvoluntary_ctxt_switches:\s+(\d+)", status).group(1))
            out[(pid, tid)] = (role, _thread_kind(pid, tid, comm), cpu, vol, invol)
    return out


def cpu_snapshot() -> dict[tuple[int, int], float]:
    """CPU time [s] of every thread of this process and its descendants, per (pid, tid)."""
    return {key: got[2] for key, got in snapshot(_descendants(os.getpid()), set()).items()}


def cpu_between(a: dict[tuple[int, int], float], b: dict[tuple[int, int], float]) -> float:
    """CPU [s] used between two :func:`cpu_snapshot` s by the threads alive at the second
    (a thread that ended in between is left out, not subtracted)."""
    return sum(cpu - a.get(key, 0.0) for key, cpu in b.items())


def _code_kind(dso: str) -> str:
    if "libpython" in dso or dso.endswith("/python3") or "python3." in dso.rsplit("/", 1)[-1]:
        return "python"
    if "zenoh" in dso:
        return "zenoh"
    if "kernel" in dso or dso.startswith("[") and "vdso" not in dso:
        return "kernel"
    if "libc" in dso or "ld-linux" in dso or "libpthread" in dso:
        return "libc"
    if "msgspec" in dso:
        return "msgspec"
    return "other"


def perf_split(data: Path, roles: dict[int, str]) -> dict[tuple[str, str], int]:
    """Samples per (role, code kind) of the run's processes in a ``perf record -a`` file."""
    text = subprocess.run(["perf", "script", "-i", str(data), "-F", "pid,tid,ip,dso"], capture_output=True,
                          text=True, check=False).stdout
    counts: dict[tuple[str, str], int] = defaultdict(int)
    for line in text.splitlines():
        m = re.match(r"\s*(\d+)/(\d+)\s+\S+\s+\((.*)\)", line)
        if m and int(m.group(1)) in roles:
            counts[(roles[int(m.group(1))], _code_kind(m.group(3)))] += 1
    return counts


class Sampler(threading.Thread):
    """Waits for the swarm to tick, then reads every thread twice ``window`` seconds apart."""

    def __init__(self, n: int, settle_s: float, window_s: float, perf: Path | None) -> None:
        super().__init__(daemon=True)
        self.n, self.settle_s, self.window_s, self.perf = n, settle_s, window_s, perf
        self.result: dict | None = None

    def run(self) -> None:
        me = {threading.get_native_id()}
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            pids = _descendants(os.getpid())
            roles = {p: _role(p) for p in pids}
            if sum(r == "agent" for r in roles.values()) >= self.n and "world" in roles.values():
                break
            time.sleep(0.2)
        else:
            return
        time.sleep(self.settle_s)
        pids = _descendants(os.getpid())
        roles = {p: _role(p) for p in pids}
        recorder = subprocess.Popen(["perf", "record", "-a", "-F", str(PERF_HZ), "-o", str(self.perf), "--", "sleep",
                                     str(self.window_s)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) \
            if self.perf else None
        t0, a = time.time_ns(), snapshot(pids, me)
        time.sleep(self.window_s)
        t1, b = time.time_ns(), snapshot(pids, me)
        if recorder is not None:
            recorder.wait()
        self.result = {"t0": t0, "t1": t1, "a": a, "b": b, "roles": roles}
        os.kill(os.getpid(), signal.SIGINT)  # the run stops as after Ctrl-C, its log and summary written


def measure_once(n: int, duration_s: float, settle_s: float, window_s: float, perf: bool, seed: int) -> dict:
    """One ``hold`` run of n agents: per-tick CPU by role and thread, switches, code, messages."""
    with tempfile.TemporaryDirectory() as tmp:
        sampler = Sampler(n, settle_s, window_s, Path(tmp) / "perf.data" if perf else None)
        sampler.start()
        summary = run_scenario(open_field(n, "hold", duration_s, seed=seed),
                               RunOptions(out_dir=Path(tmp) / "run", quiet=True)).summary
        sampler.join()
        got = sampler.result
        if got is None:
            raise SystemExit(f"N={n}: the run ended before the window closed; give a longer --duration")
        log = read_log(Path(tmp) / "run" / "log.mcap")
        ticks = sum(1 for r in log.iter_messages("commflock/*/world/state") if got["t0"] <= r.log_time_ns < got["t1"])
        kinds: dict[str, int] = defaultdict(int)
        for r in log.iter_messages("commflock/**"):
            if got["t0"] <= r.log_time_ns < got["t1"]:
                kinds[r.key.split("/")[-1]] += 1
        cpu: dict[tuple[str, str], float] = defaultdict(float)
        switches: dict[tuple[str, str], float] = defaultdict(float)
        for key, (role, kind, c1, v1, i1) in got["b"].items():
            if key not in got["a"]:
                continue
            _, _, c0, v0, i0 = got["a"][key]
            cpu[(role, kind)] += c1 - c0
            switches[(role, kind)] += (v1 - v0) + (i1 - i0)
        out = {"ticks": ticks, "rtf": summary["real_time_factor"], "wall_s": (got["t1"] - got["t0"]) / 1e9,
               "cpu": {k: 1e3 * v / ticks for k, v in cpu.items()},
               "switches": {k: v / ticks for k, v in switches.items()},
               "messages": {k: v / ticks for k, v in kinds.items()}}
        if perf:
            counts = perf_split(Path(tmp) / "perf.data", got["roles"])
            out["code"] = {k: 1e3 * v / PERF_HZ / ticks for k, v in counts.items()}
        return out


def _median(runs: list[dict], field: str, key) -> float:
    return statistics.median(r[field].get(key, 0.0) for r in runs)


def report(n: int, runs: list[dict]) -> None:
    """Print the medians of the runs at one N."""
    ticks = statistics.median(r["ticks"] for r in runs)
    rate = statistics.median(r["ticks"] / r["wall_s"] for r in runs)
    print(f"\nN = {n}: {len(runs)} runs, {ticks:.0f} ticks in the window, {rate / 10:.2f} RTF in the window, "
          f"run RTF {statistics.median(r['rtf'] for r in runs):.2f}")
    print(f"  CPU per tick [ms] by thread     {' '.join(f'{t:>8}' for t in THREADS)} {'total':>8}")
    grand = 0.0
    for role in ROLES:
        row = [_median(runs, "cpu", (role, t)) for t in THREADS]
        total = statistics.median(sum(v for (ro, _), v in r["cpu"].items() if ro == role) for r in runs)
        if total < 0.05:
            continue
        grand += total
        print(f"  {role:30} {' '.join(f'{v:8.2f}' for v in row)} {total:8.2f}")
    print(f"  {'all':30} {'':{9 * len(THREADS)}}{grand:8.2f}  (2 cores: {grand / 2:.2f} ms of wall a tick)")
    per_agent = [_median(runs, "switches", ("agent", t)) / n for t in THREADS]
    print(f"  switches per tick, per agent   {' '.join(f'{v:8.2f}' for v in per_agent)}")
    for role in ("world", "recorder", "orchestrator"):
        row = [_median(runs, "switches", (role, t)) for t in THREADS]
        print(f"  switches per tick, {role:12}{' '.join(f'{v:8.1f}' for v in row)}")
    if "code" in runs[0]:
        print(f"  CPU per tick [ms] by code      {' '.join(f'{c:>8}' for c in CODE)} {'total':>8}")
        for role in ROLES:
            row = [_median(runs, "code", (role, c)) for c in CODE]
            if sum(row) < 0.05:
                continue
            print(f"  {role:30} {' '.join(f'{v:8.2f}' for v in row)} {sum(row):8.2f}")
    msgs = {k: statistics.median(r["messages"].get(k, 0.0) for r in runs) for k in runs[0]["messages"]}
    print("  messages per tick in the log: " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(msgs.items()) if v >= 0.5))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=600.0,
                        help="simulated seconds planned per run; it is stopped once the window closes")
    parser.add_argument("--settle", type=float, default=2.0, help="wall seconds of ticking before the window")
    parser.add_argument("--window", type=float, default=6.0, help="wall seconds measured")
    parser.add_argument("--perf", action="store_true", help="also split the CPU by code with perf record -a")
    args = parser.parse_args()
    if args.perf and shutil.which("perf") is None:
        raise SystemExit("bench/round_time.py --perf: perf is not on PATH")
    print(f"hold, open field, dt 0.1 s, lock-step; window {args.window} s after {args.settle} s of ticking; "
          f"medians of {args.repeats}; load {os.getloadavg()[0]:.1f}")
    for n in args.sizes:
        runs = [measure_once(n, args.duration, args.settle, args.window, args.perf, seed=r) for r in range(args.repeats)]
        report(n, runs)
    print(f"\nload at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
