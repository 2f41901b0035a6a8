"""How many robot processes run in real time on this machine.

For N agent processes flocking (or another behavior) in an open field in lock-step, one
planning round per tick (dt = 0.1 s), this prints the real-time factor (median over
repeats), the launch time until every agent's token is present, memory (the largest sum
of the processes' RSS, the largest total PSS of them all, the agents' PSS at mid-run),
where a round's time goes (the world's
publishing and physics, the slowest agent's step, the rest of the wait: the bus), the CPU
each role used per tick (from the processes' own reports: robust on a loaded machine),
and a same-process baseline: the same N with a behavior that computes nothing (``hold``),
so the ratio of the two real-time factors is what the control computation costs.

    python bench/scale.py --sizes 10 20 50 100 --repeats 3 --duration 30

``--two-hosts`` (root, where network namespaces can be made) runs each N once on one host
and once split over two namespaces joined by a veth pair (tests/twohosts.py: agents
N/2..N-1 on host B behind a router with mTLS, logins and access control) and prints the
real-time factors side by side:

    sudo python bench/scale.py --two-hosts --sizes 20 --repeats 2 --duration 10
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from commflock.bus.log import read_log
from commflock.bus.messages import MessageError, Status, WorldState, decode_as
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.runtime.run import RunOptions, run_scenario


def open_field_table(n: int, behavior: str, duration_s: float, seed: int, radio: bool = False) -> dict:
    """The scenario table of an open field of n agents on a 2 m grid; ``radio``: a base station."""
    side = int(np.ceil(np.sqrt(n)))
    spacing = 2.0
    half = side * spacing
    extra = {"radio": {"environment": "lab", "base_stations": [{"position": [0.0, 0.0]}]}} if radio else {}
    return {**extra,
        "name": f"scale-{n}", "seed": seed, "duration_s": duration_s, "dt_s": 0.1, "deadline_s": 5.0,
        "world": {"bounds": [-half - 40, -half - 40, half + 60, half + 60]},
        "goal": {"position": [half + 50, half + 50], "radius_m": 2.0},
        "groups": [{"count": n, "behavior": behavior, "radius_m": 0.2, "v_max": 1.0, "r_max_m": 3.0,
                    "start": {"kind": "grid", "origin": [-half / 2, -half / 2], "spacing_m": spacing,
                              "columns": side},
                    # flocking's own parameters; hold takes none (an unknown key is refused)
                    "params": {"d": 2.0, "k_phi": 1.0} if behavior == "flocking" else {}}],
    }


def open_field(n: int, behavior: str, duration_s: float, seed: int, radio: bool = False):
    """An open field of n agents on a 2 m grid; ``radio``: a base station and the radio process."""
    return parse_scenario(open_field_table(n, behavior, duration_s, seed, radio), source="bench:scale")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def scenario_toml(table: dict) -> str:
    """A scenario table as TOML text: its tables as sections, lists of tables as ``[[...]]``."""
    head = [f"{k} = {_toml_value(v)}" for k, v in table.items() if not isinstance(v, (dict, list))
            or (isinstance(v, list) and not any(isinstance(x, dict) for x in v))]
    body = []
    for k, v in table.items():
        if isinstance(v, dict):
            body += ["", f"[{k}]", *(f"{a} = {_toml_value(b)}" for a, b in v.items())]
        elif isinstance(v, list) and any(isinstance(x, dict) for x in v):
            for item in v:
                body += ["", f"[[{k}]]", *(f"{a} = {_toml_value(b)}" for a, b in item.items())]
    return "\n".join(head + body) + "\n"


def breakdown(log_path: Path) -> dict[str, float]:
    """Medians per tick [ms]: world publish, physics, wait; slowest agent step; bus; one step's CPU;
    and ``ticking_rtf``, the real-time factor of the ticking alone (first to last world state)."""
    log = read_log(log_path)
    world = {"publish_ms": [], "physics_ms": [], "wait_ms": []}
    received = []  # (the recorder's receipt [ns], simulated time [s]) of each world state
    for rec in log.iter_messages("commflock/*/world/state"):
        try:
            st = decode_as(rec.payload, WorldState)
        except MessageError:
            continue
        received.append((rec.log_time_ns, st.t))
        for key in world:
            if key in st.timing:
                world[key].append(st.timing[key])
    slowest: dict[int, float] = {}
    step_cpu: list[float] = []
    for rec in log.iter_messages("commflock/*/agent/*/status"):
        try:
            st = decode_as(rec.payload, Status)
        except MessageError:
            continue
        slowest[st.k] = max(slowest.get(st.k, 0.0), float(st.extra.get("compute_ms", 0.0)))
        step_cpu.append(float(st.extra.get("compute_cpu_ms", float("nan"))))
    out = {k: statistics.median(v) if v else float("nan") for k, v in world.items()}
    out["slowest_agent_ms"] = statistics.median(slowest.values()) if slowest else float("nan")
    out["step_cpu_ms"] = statistics.median(step_cpu) if step_cpu else float("nan")
    out["bus_ms"] = out["wait_ms"] - out["slowest_agent_ms"]
    # the ticking alone: from the first world state received to the last
    (wall0, sim0), (wall1, sim1) = (min(received), max(received)) if received else ((0, 0.0), (0, 0.0))
    span_s = (wall1 - wall0) / 1e9
    out["ticking_rtf"] = (sim1 - sim0) / span_s if span_s > 0 else float("nan")
    return out


def _cpu_per_tick(summary: dict) -> dict[str, float]:
    """CPU milliseconds per tick by role (agents summed), from the processes' own reports.

    Agents and the world count from their first tick (start-up is not a tick's cost:
    in a 100-tick run an agent's start-up was a fifth of its CPU); the recorder and the
    orchestrator report their whole run.
    """
    ticks = max(1, int(summary["ticks"]))
    cpu = {**summary.get("cpu_s", {}), **summary.get("cpu_ticking_s", {})}
    return {role: 1e3 * v / ticks for role, v in cpu.items()}


def measure(n: int, behavior: str, duration_s: float, repeats: int, pin: bool = True,
            radio: bool = False) -> dict[str, float]:
    """Medians over ``repeats`` runs of N agents with ``behavior`` (and the radio process).

    Every run reads its processes' PSS on a thread of the orchestrator's at the lowest CPU
    priority (at N = 100 a sample costs about 0.5 s of CPU: ``pss_cost.py``), once half-way and
    every 30 s, so the figures come from the timed runs themselves.
    """
    rtfs, launches, rss, pss, agents_pss, parts, cpus = [], [], [], [], [], [], []
    for r in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            s = run_scenario(open_field(n, behavior, duration_s, seed=r, radio=radio),
                             RunOptions(out_dir=Path(tmp), quiet=True, pin_agents=pin)).summary
            rtfs.append(s["real_time_factor"])
            launches.append(s["launch_s"])
            rss.append(s["rss_sum_mb"])
            pss.append(s["peak_memory_mb"] if s["peak_memory_mb"] is not None else float("nan"))
            agents_pss.append(s["agents_pss_mb"] if s["agents_pss_mb"] is not None else float("nan"))
            parts.append(breakdown(Path(tmp) / "log.mcap"))
            cpus.append(_cpu_per_tick(s))
    out = {k: statistics.median(p[k] for p in parts) for k in parts[0]}
    out.update(rtf=statistics.median(rtfs), launch_s=statistics.median(launches), rss_mb=statistics.median(rss),
               total_pss_mb=statistics.median(pss), pss_mb=statistics.median(agents_pss))
    for role in ("agent", "world", "recorder", "orchestrator", "radio"):
        out[f"cpu_{role}"] = statistics.median(c.get(role, float("nan")) for c in cpus)
    return out


def measure_two_hosts(n: int, behavior: str, duration_s: float, repeats: int) -> dict[str, float]:
    """Medians over ``repeats`` of the same field on one host and over two namespaces.

    One host: ``run_scenario`` as in :func:`measure` (closed bus, agents pinned). Two hosts:
    the commands of docs/multi-machine.md through ``tests/twohosts.py``, agents
    n//2..n-1 on host B (``commflock agent``, not pinned), TLS + logins + access control on
    the link; the figures are host A's summary.
    """
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from twohosts import HostPair, security_init, start_two_hosts, unavailable_reason

    reason = unavailable_reason()
    if reason:
        raise SystemExit(f"bench/scale.py --two-hosts: {reason}")
    remote = tuple(range(n // 2, n))
    rows: dict[str, list[float]] = {}

    def note(prefix: str, summary: dict, log: Path) -> None:
        for key, value in (("rtf", summary["real_time_factor"]), ("launch_s", summary["launch_s"]),
                           ("bus_ms", breakdown(log)["bus_ms"]), ("alive", summary["agents"]["alive_at_end"]),
                           ("misses", summary["deadline_misses"])):
            rows.setdefault(f"{prefix}_{key}", []).append(float(value))

    with tempfile.TemporaryDirectory() as tmp, HostPair() as pair:
        work = Path(tmp)
        secrets = security_init(work / "secrets", remote, pair)
        for r in range(repeats):
            one = work / f"one-{r}"
            note("one", run_scenario(open_field(n, behavior, duration_s, seed=r),
                                     RunOptions(out_dir=one, quiet=True)).summary, one / "log.mcap")
            path = work / f"field-{r}.toml"
            path.write_text(scenario_toml(open_field_table(n, behavior, duration_s, seed=r)))
            two = work / f"two-{r}"
            swarm = start_two_hosts(pair, path, f"scale2-{n}-{r}", remote, two, work, secrets=secrets)
            try:
                status = swarm.wait_run(600.0)
            finally:
                swarm.stop()
            if status != 0:
                raise SystemExit(f"two-host run of {n} agents failed: {swarm.outputs['run'][1][-2000:]}")
            note("two", json.loads((two / "summary.json").read_text()), two / "log.mcap")
    return {k: statistics.median(v) for k, v in rows.items()}


def main_two_hosts(args: argparse.Namespace) -> None:
    """The ``--two-hosts`` table: RTF on one host against the same run split over two."""
    print(f"behavior {args.behavior}, dt 0.1 s, {args.duration} s simulated, {args.repeats} repeats; medians; "
          "two hosts: network namespaces on this machine, agents N/2..N-1 on host B over mTLS")
    print(f"{'N':>5} {'RTF one':>8} {'RTF two':>8} {'two/one':>8} {'bus one':>8} {'bus two':>8} "
          f"{'launch one':>10} {'launch two':>10} {'alive two':>9} {'misses two':>10}")
    for n in args.sizes:
        m = measure_two_hosts(n, args.behavior, args.duration, args.repeats)
        print(f"{n:5d} {m['one_rtf']:8.2f} {m['two_rtf']:8.2f} {m['two_rtf'] / m['one_rtf']:8.2f} "
              f"{m['one_bus_ms']:8.2f} {m['two_bus_ms']:8.2f} {m['one_launch_s']:10.2f} {m['two_launch_s']:10.2f} "
              f"{m['two_alive']:9.0f} {m['two_misses']:10.0f}", flush=True)
    print("bus: median per tick of the world's wait less the slowest agent's step [ms]; launch: until every "
          "agent's token was present [s]")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50, 100])
    parser.add_argument("--repeats", type=int, default=3)
    # 30 s: the first second of a run (cold caches, first steps) weighs on a 10 s one
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--behavior", default="flocking")
    parser.add_argument("--baseline", default="hold",
                        help="behavior of the same-process baseline run at each N (the messaging floor)")
    parser.add_argument("--no-pin", action="store_true", help="agents not kept on one CPU each (RunOptions.pin_agents)")
    parser.add_argument("--radio", action="store_true",
                        help="a base station in the field: the radio process computes every link each tick")
    parser.add_argument("--two-hosts", action="store_true",
                        help="each N on one host and split over two network namespaces (needs root)")
    args = parser.parse_args()
    if args.two_hosts:
        main_two_hosts(args)
        return
    print(f"behavior {args.behavior} (baseline {args.baseline}), dt 0.1 s, {args.duration} s simulated, "
          f"{args.repeats} repeats; medians; agents {'free' if args.no_pin else 'pinned round-robin'}; "
          f"radio {'on' if args.radio else 'off'}")
    print(f"{'N':>5} {'RTF':>7} {'base RTF':>8} {'ratio':>6} {'ticking':>8} {'base':>6} {'launch s':>9} {'RSS MB':>8} {'all PSS':>8} {'PSS MB':>8} {'PSS/ag':>7} "
          f"{'publish':>8} {'physics':>8} {'slowest':>8} {'bus':>8} | CPU ms/tick: {'agents':>7} {'/agent':>7} "
          f"{'step':>6} {'world':>6} {'rec':>6} {'orch':>6} {'radio':>6}")
    for n in args.sizes:
        m = measure(n, args.behavior, args.duration, args.repeats, pin=not args.no_pin, radio=args.radio)
        base = measure(n, args.baseline, args.duration, args.repeats, pin=not args.no_pin, radio=args.radio)
        print(f"{n:5d} {m['rtf']:7.2f} {base['rtf']:8.2f} {base['rtf'] / m['rtf']:6.2f} {m['ticking_rtf']:8.2f} "
              f"{base['ticking_rtf']:6.2f} {m['launch_s']:9.2f} "
              f"{m['rss_mb']:8.0f} {m['total_pss_mb']:8.0f} {m['pss_mb']:8.0f} {m['pss_mb'] / n:7.1f} {m['publish_ms']:8.2f} {m['physics_ms']:8.2f} "
              f"{m['slowest_agent_ms']:8.2f} {m['bus_ms']:8.2f} | {'':13}{m['cpu_agent']:7.1f} "
              f"{m['cpu_agent'] / n:7.2f} {m['step_cpu_ms']:6.2f} {m['cpu_world']:6.1f} {m['cpu_recorder']:6.1f} "
              f"{m['cpu_orchestrator']:6.1f} {m['cpu_radio']:6.1f}",
              flush=True)
    print("ratio: baseline RTF / behavior RTF (what the behavior's computation costs over the messaging floor)")
    print("RTF: the run's, simulated over wall time from the first tick's start to the end of the stop (every "
          "process gone, the log closed); ticking: the ticks alone, from the first world state to the last (base: "
          "the baseline's)")
    print("step: median CPU of one agent's planning step inside the run (its thread's CPU time); /agent less "
          "step is what the messaging costs an agent per tick")
    print("RSS MB: rss_sum_mb, the largest sum of the processes' resident sets (a shared page counted in every "
          "process that maps it); PSS MB: agents_pss_mb, the agents' proportional set at mid-run, PSS/ag the same "
          "per agent process; all PSS: peak_memory_mb, the largest total PSS of all the run's processes")
    print("targets: N=20 RTF >= 10, N=100 RTF >= 1, N=200 RTF >= 0.5, 100 agents alive < 3 s, 100 agents < 2 GB PSS")


if __name__ == "__main__":
    main()
