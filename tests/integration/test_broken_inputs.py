"""A corpus of broken inputs: each gets one line naming the problem, never a traceback or a hang.

Every case runs the real command line in a subprocess (so argparse, the exit status and what
reaches the terminal are what a user sees).
"""

from __future__ import annotations

import io
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from common import run, small_scenario

pytestmark = pytest.mark.integration

GOOD = '''name = "t"
seed = 1
duration_s = 1.0
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[goal]
position = [3.0, 3.0]
radius_m = 0.5
[[groups]]
count = 3
behavior = "hold"
radius_m = 0.2
start = { kind = "grid", origin = [-2.0, -2.0], spacing_m = 1.0, columns = 3 }
'''


@dataclass(frozen=True)
class Case:
    """One broken input: the command's words ({dir} is the case folder), what the line must say."""

    name: str
    args: tuple[str, ...]
    says: str
    status: int = 2
    toml: str | bytes | None = None  # written to {dir}/s.toml


OBSTACLE = "[[world.obstacles]]\npolygon = {}\n"
def fault(target: str) -> str:
    return GOOD.replace("[[groups]]", f'[[faults]]\nat_s = 0.5\naction = "kill"\ntarget = "{target}"\n\n[[groups]]')


#: four walls round the goal (3, 3)
RING = ("[[1.5, 1.5], [4.5, 1.5], [4.5, 2.0], [1.5, 2.0]]", "[[1.5, 4.0], [4.5, 4.0], [4.5, 4.5], [1.5, 4.5]]",
        "[[1.5, 2.0], [2.0, 2.0], [2.0, 4.0], [1.5, 4.0]]", "[[4.0, 2.0], [4.5, 2.0], [4.5, 4.0], [4.0, 4.0]]")


def scenario(name: str, says: str, text: str | bytes) -> Case:
    return Case(name, ("validate", "{dir}/s.toml"), says, toml=text)


def edit(old: str, new: str) -> str:
    assert old in GOOD
    return GOOD.replace(old, new)


SCENARIOS = [
    scenario("not utf-8", "not UTF-8", b"\xff\xfe name = 1"),
    scenario("not toml", "not valid TOML", "name = "),
    scenario("empty file", "field 'name'", ""),
    scenario("duration a string", "duration_s", edit("duration_s = 1.0", 'duration_s = "x"')),
    scenario("dt negative", "dt_s", edit("duration_s = 1.0", "duration_s = 1.0\ndt_s = -0.1")),
    scenario("count zero", "groups[0].count", edit("count = 3", "count = 0")),
    scenario("count negative", "groups[0].count", edit("count = 3", "count = -2")),
    scenario("count a string", "groups[0].count", edit("count = 3", 'count = "three"')),
    scenario("start kind", "groups[0].start.kind", edit('kind = "grid"', 'kind = "spiral"')),
    scenario("radius negative", "groups[0].radius_m", edit("radius_m = 0.2", "radius_m = -0.2")),
    scenario("no groups", "groups", GOOD.split("[[groups]]")[0]),
    scenario("unknown field", "colour", edit("seed = 1", 'seed = 1\ncolour = "red"')),
    scenario("unknown mode", "mode", edit("seed = 1", 'seed = 1\nmode = "warp"')),
    scenario("seed negative", "seed", edit("seed = 1", "seed = -1")),
    scenario("seed not whole", "seed", edit("seed = 1", "seed = 1.5")),
    scenario("unknown vehicle", "groups[0].vehicle", edit("radius_m = 0.2", 'radius_m = 0.2\nvehicle = "hovercraft"')),
    scenario("radio typo", "radio.nominal_bps", GOOD + "[radio]\nnominal_bps = -5\n"),
    scenario("goal radius a list", "goal.radius_m", edit("radius_m = 0.5", "radius_m = [0.5]")),
    scenario("start spacing zero", "groups[0].start", edit("spacing_m = 1.0", "spacing_m = 0.0")),
    scenario("start outside the map", "groups[0].start", edit("origin = [-2.0, -2.0]", "origin = [20.0, -2.0]")),
    scenario("fault action", "faults[0]", GOOD.replace("[[groups]]", '[[faults]]\nat_s = 0.5\naction = "explode"\n'
                                                       'target = "agent/1"\n\n[[groups]]')),
    scenario("no tick", "duration_s", edit("duration_s = 1.0", "duration_s = 0.05")),
    scenario("bounds reversed", "world.bounds", edit("[-5.0, -5.0, 5.0, 5.0]", "[5.0, -5.0, -5.0, 5.0]")),
    scenario("bounds too short", "world.bounds", edit("[-5.0, -5.0, 5.0, 5.0]", "[-5.0, 5.0]")),
    scenario("bounds infinite", "world.bounds", edit("[-5.0, -5.0, 5.0, 5.0]", "[-inf, -5.0, inf, 5.0]")),
    scenario("bounds nan", "world.bounds", edit("[-5.0, -5.0, 5.0, 5.0]", "[nan, -5.0, 5.0, 5.0]")),
    scenario("goal nan", "goal.position", edit("position = [3.0, 3.0]", "position = [nan, 3.0]")),
    scenario("goal outside the map", "goal.position", edit("position = [3.0, 3.0]", "position = [30.0, 3.0]")),
    scenario("goal in an obstacle", "goal.position", GOOD + OBSTACLE.format("[[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]")),
    scenario("goal walled off", "goal.position", edit('"hold"', '"flocking"') + "".join(
        OBSTACLE.format(ring) for ring in RING)),
    scenario("goal missing", "goal.position", edit('"hold"', '"goto"').replace("[goal]\nposition = [3.0, 3.0]\n", "[goal]\n")),
    scenario("behavior not one", "groups[0].behavior", edit('"hold"', '"os:getcwd"')),
    scenario("obstacle a line", "world.obstacles[0].polygon", GOOD + OBSTACLE.format("[[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]")),
    scenario("obstacle empty", "world.obstacles[0].polygon", GOOD + OBSTACLE.format("[]")),
    scenario("obstacle outside the map", "world.obstacles[0].polygon",
             GOOD + OBSTACLE.format("[[10.0, 10.0], [11.0, 10.0], [11.0, 11.0]]")),
    scenario("start in an obstacle", "groups[0].start", GOOD + OBSTACLE.format("[[-2.5, -2.5], [-1.5, -2.5], [-2.0, -1.5]]")),
    scenario("fault on agent 99", "faults[0].target", fault("agent/99")),
    scenario("fault on no role", "faults[0].target", fault("agent/x")),
    scenario("fault on no radio", "faults[0].target", fault("radio")),
    scenario("group over the cap", "groups[0].count", edit("count = 3", "count = 20000")),
    scenario("name a path", "field 'name'", edit('name = "t"', 'name = "../../x"')),
    scenario("name absolute", "field 'name'", edit('name = "t"', 'name = "/abs"')),
    scenario("name empty", "field 'name'", edit('name = "t"', 'name = ""')),
    scenario("name with nul", "field 'name'", edit('name = "t"', 'name = "a\\u0000b"')),
]

CLI = [
    Case("unknown command", ("frobnicate",), "invalid choice"),
    Case("unknown option", ("run", "hold", "--bogus"), "unrecognized arguments"),
    Case("seed not a number", ("run", "hold", "--seed", "abc"), "--seed"),
    Case("agents not a number", ("run", "hold", "--agents", "many"), "--agents"),
    Case("agents zero", ("run", "hold", "--agents", "0"), "--agents"),
    Case("run agents over the cap", ("run", "hold", "--agents", "20000"), "--agents"),
    Case("validate agents over the cap", ("validate", "hold", "--agents", "20000"), "--agents"),
    Case("validate no tick", ("validate", "hold", "--duration", "0.01"), "duration_s"),
    Case("run name a path", ("run", "hold", "--run-name", "../x", "--out", "{dir}/out"), "--run-name"),
    Case("duration not a number", ("run", "hold", "--duration", "long"), "--duration"),
    Case("duration negative", ("run", "hold", "--duration", "-1"), "--duration"),
    Case("listen garbage", ("run", "hold", "--listen", "garbage"), "not an endpoint"),
    Case("listen port too big", ("run", "hold", "--listen", "tcp/127.0.0.1:99999"), "port"),
    Case("listen unknown protocol", ("run", "hold", "--listen", "carrier-pigeon/x:1"), "unknown protocol"),
    Case("no such scenario", ("run", "no-such-scenario"), "no-such-scenario"),
    Case("validate missing file", ("validate", "{dir}/missing.toml"), "missing.toml"),
    Case("run into /proc", ("run", "hold", "--out", "/proc/commflock-x"), "/proc/commflock-x"),
    Case("replay rate zero", ("replay", "{log}", "--rate", "0"), "--rate"),
    Case("replay rate negative", ("replay", "{log}", "--rate", "-2"), "--rate"),
    Case("replay rate infinite", ("replay", "{log}", "--rate", "inf"), "--rate"),
    Case("replay rate a word", ("replay", "{log}", "--rate", "fast"), "--rate"),
    Case("replay connect garbage", ("replay", "{log}", "--connect", "nowhere"), "not an endpoint"),
    Case("replay connect no router", ("replay", "{log}", "--connect", "tcp/127.0.0.1:1"), "Unable to connect"),
    Case("render to .txt", ("render", "{log}", "--out", "{dir}/x.txt"), ".png"),
    Case("render into /proc", ("render", "{log}", "--out", "/proc/commflock-x/a.png"), "/proc/commflock-x"),
    Case("export into /proc", ("export", "{log}", "--foxglove", "/proc/commflock-x.mcap"), "/proc/commflock-x"),
    Case("sweep bad --set", ("sweep", "hold", "--seeds", "1", "--set", "bad", "--out", "{dir}/sw"), "--set"),
    Case("sweep seeds a word", ("sweep", "hold", "--seeds", "one", "--out", "{dir}/sw"), "--seeds"),
    Case("steer no run", ("steer", "no-such-run", "10"), "no-such-run"),
    Case("kill no run", ("kill", "no-such-run", "agent/1"), "no-such-run"),
    Case("watch no run", ("watch", "no-such-run"), "no-such-run"),
    Case("router listen garbage", ("router", "--listen", "garbage"), "not an endpoint"),
    Case("agent no router", ("agent", "--connect", "tcp/127.0.0.1:1", "--run", "x", "--id", "0", "--scenario",
                             "hold"), "Unable to connect"),
    Case("agent id a word", ("agent", "--connect", "tcp/127.0.0.1:1", "--run", "x", "--id", "zero", "--scenario",
                             "hold"), "--id"),
]

LOGS = [
    Case(f"{command} {what}", (command, "{dir}/" + what + ".mcap", *extra), says, status)
    for command, extra in (("inspect", ()), ("replay", ("--check",)), ("render", ("--out", "{dir}/o.png")),
                           ("export", ("--foxglove", "{dir}/o.mcap")), ("summarize", ("--out", "{dir}/sum")))
    for what, says, status in (("empty", "empty", 2), ("text", "not an MCAP file", 2), ("missing", "no such", 2))
] + [
    Case("inspect a folder", ("inspect", "{dir}"), "folder"),
    Case("inspect a flipped byte", ("inspect", "{dir}/flipped.mcap"), "", 1),
    Case("replay --check a flipped byte", ("replay", "{dir}/flipped.mcap", "--check"), "corrupt"),
    Case("replay --check a log cut in its first chunk", ("replay", "{dir}/half.mcap", "--check"), "truncated"),
]


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> Path:
    """A real run's log and broken copies of it: empty, text, cut in half, one byte flipped."""
    folder = tmp_path_factory.mktemp("logs")
    run(small_scenario(ticks=30), folder / "run")
    good = (folder / "run" / "log.mcap").read_bytes()
    (folder / "empty.mcap").write_bytes(b"")
    (folder / "text.mcap").write_text("this is not a log\n")
    stream, offset, chunks = io.BytesIO(good), 8, []
    for record in StreamReader(stream, emit_chunks=True).records:
        start, offset = offset, stream.tell()
        if isinstance(record, Chunk):
            chunks.append((start, offset))
    first_start, first_end = chunks[0]
    (folder / "half.mcap").write_bytes(good[: (first_start + first_end) // 2])  # cut inside the first chunk
    flipped = bytearray(good)
    flipped[chunks[len(chunks) // 2][1] - 3] ^= 0x01
    (folder / "flipped.mcap").write_bytes(bytes(flipped))
    return folder


def _run_case(case: Case, folder: Path, log: Path) -> tuple[Case, subprocess.CompletedProcess | None]:
    folder.mkdir(parents=True, exist_ok=True)
    if case.toml is not None:
        (folder / "s.toml").write_bytes(case.toml if isinstance(case.toml, bytes) else case.toml.encode())
    args = [a.format(dir=folder, log=log) for a in case.args]
    env_dir = folder / "state"
    try:
        done = subprocess.run([sys.executable, "-m", "commflock", *args], capture_output=True, text=True,
                              timeout=60, env={**__import__("os").environ, "COMMFLOCK_STATE_DIR": str(env_dir)})
    except subprocess.TimeoutExpired:
        return case, None
    return case, done


ALL = SCENARIOS + CLI + LOGS


def test_the_corpus_is_large_enough():
    assert len(ALL) >= 60 and len({c.name for c in ALL}) == len(ALL)


def test_every_broken_input_gets_one_line(tmp_path, logs):
    # logs' copies live in their own folder; the cases of a log command refer to them by {dir}
    def folder_for(case: Case) -> Path:
        return logs if case in LOGS else tmp_path / case.name.replace(" ", "_").replace("/", "_")

    with ThreadPoolExecutor(max_workers=4) as pool:
        results = list(pool.map(lambda c: _run_case(c, folder_for(c), logs / "run" / "log.mcap"), ALL))
    problems = []
    for case, done in results:
        if done is None:
            problems.append(f"{case.name}: hung (no answer in 60 s)")
            continue
        lines = [line for line in done.stderr.splitlines() if line.strip()]
        if "Traceback" in done.stderr or "internal error" in done.stderr:
            problems.append(f"{case.name}: traceback or internal error: {done.stderr[-300:]}")
        elif done.returncode != case.status:
            problems.append(f"{case.name}: exit {done.returncode}, expected {case.status}: {done.stderr.strip()[:200]}")
        elif case.status == 2 and len(lines) != 1:
            problems.append(f"{case.name}: {len(lines)} lines on stderr: {done.stderr.strip()[:300]}")
        elif case.says and case.says not in done.stderr:
            problems.append(f"{case.name}: does not say {case.says!r}: {done.stderr.strip()[:200]}")
    assert not problems, "\n".join(problems)
