"""Pictures from a log: final state, animation, radio map and time series."""

import subprocess
import sys

import pytest
from PIL import Image

from commflock.bus.scenario import parse_scenario
from common import run

pytestmark = pytest.mark.integration


def test_render_png_gif_radio_and_plots(tmp_path):
    scenario = parse_scenario({
        "name": "render", "seed": 2, "duration_s": 3.0,
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0],
                  "obstacles": [{"polygon": [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]}]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "radio": {"environment": "lab", "base_stations": [{"position": [4.0, -4.0]}]},
        "groups": [{"count": 3, "behavior": "goto", "v_max": 0.5,
                    "start": {"kind": "line", "origin": [-3.0, -3.0], "spacing_m": 1.0}}],
    }, source="test:render")
    run(scenario, tmp_path)
    log = tmp_path / "log.mcap"
    for out, extra in ((tmp_path / "final.png", ["--radio", "--plots", "rssi,distances,mode,buffer,lag"]),
                       (tmp_path / "anim.gif", ["--max-frames", "10"]),
                       (tmp_path / "anim.mp4", ["--max-frames", "10"])):
        proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "render", str(log), "--out", str(out),
                               *extra], capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        if out.suffix == ".mp4":
            assert out.read_bytes()[4:8] == b"ftyp" and out.stat().st_size > 5000
            continue
        assert Image.open(out).size[0] > 300
    assert Image.open(tmp_path / "anim.gif").n_frames == 10
    for name in ("rssi", "distances", "mode", "buffer", "lag"):
        assert (tmp_path / f"{name}.png").stat().st_size > 5000
    bad = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "render", str(log), "--out",
                          str(tmp_path / "x.png"), "--plots", "nonsense"], capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown series" in bad.stderr and "Traceback" not in bad.stderr
