"""Benchmark of the multipath fading field (commflock.radio.channel.MultipathField).

Prints the evaluation throughput of ``MultipathField.power_gain_db`` in points per second
(median over repeats) for 1e3, 1e4 and 1e5 points, and the speed-up over a naive
per-point, per-wave pure-Python loop computing the same sum of plane waves, measured in
the same process on a small batch (and checked to give the same values).

Usage::

    python bench/radio.py [--waves 128] [--repeats 5]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np

from commflock.radio.channel import MultipathField, wavelength_m

__all__ = ["main", "naive_power_gain_db", "points_per_second"]


def naive_power_gain_db(field: MultipathField, points: np.ndarray) -> list[float]:
    """The field's dB gain computed point by point and wave by wave in pure Python.

    Uses the field's wave table (an implementation detail, read only here) and supports
    the default options only (Rayleigh, static, omnidirectional).
    """
    kx, ky, ph = field._kx.tolist(), field._ky.tolist(), field._phase.tolist()
    amp = field._scatter_amp
    out = []
    for x, y in points.tolist():
        re = im = 0.0
        for a, b, p in zip(kx, ky, ph):
            arg = a * x + b * y + p
            re += math.cos(arg)
            im += math.sin(arg)
        out.append(10.0 * math.log10(max((re * re + im * im) * amp * amp, 1e-30)))
    return out


def points_per_second(fn, n_points: int, repeats: int) -> float:
    """Median over ``repeats`` of ``n_points / elapsed`` for one call of ``fn()``."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        rates.append(n_points / (time.perf_counter() - t0))
    return statistics.median(rates)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--waves", type=int, default=128, help="plane waves in the field")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per size (median)")
    args = parser.parse_args(argv)
    if args.waves < 1 or args.repeats < 1:
        parser.error("--waves and --repeats must be positive")

    field = MultipathField(wavelength_m(2.4e9), seed=1, n_waves=args.waves)
    rng = np.random.default_rng(0)
    print(f"MultipathField, {args.waves} waves, median of {args.repeats} repeats")
    vectorised = {}
    for n in (1_000, 10_000, 100_000):
        pts = rng.uniform(-10.0, 10.0, (n, 2))
        field.power_gain_db(pts[:10])  # warm-up
        reps = args.repeats if n < 100_000 else max(1, min(args.repeats, 3))
        vectorised[n] = points_per_second(lambda: field.power_gain_db(pts), n, reps)
        print(f"  {n:>7d} points: {vectorised[n]:12.0f} points/s")

    small = rng.uniform(-10.0, 10.0, (200, 2))
    ref = np.asarray(naive_power_gain_db(field, small))
    # the library rounds reduced phases to float32 for the trigonometry: ~1e-5 dB apart
    np.testing.assert_allclose(ref, field.power_gain_db(small), atol=1e-3)
    naive_repeats = max(1, min(args.repeats, 3))
    naive = points_per_second(lambda: naive_power_gain_db(field, small), len(small), naive_repeats)
    print(f"  naive Python loop ({len(small)} points): {naive:10.0f} points/s")
    for n, rate in vectorised.items():
        print(f"  speed-up at {n:>7d} points: x{rate / naive:.0f}")
    radio_tick(args.repeats)
    return 0


def radio_tick(repeats: int) -> None:
    """The radio process's work per tick (link figures for every agent, frame deliveries)."""
    import time

    from commflock.bus.scenario import parse_scenario
    from commflock.radio.model import RadioModel

    print("radio process work per tick (lab field, one base station), median over ticks")
    base = None
    for n in (20, 100):
        scenario = parse_scenario({
            "name": "bench", "world": {"bounds": [0.0, 0.0, 100.0, 100.0]},
            "radio": {"environment": "lab", "base_stations": [{"position": [50.0, 50.0]}]},
            "groups": [{"count": n, "start": {"kind": "grid", "origin": [10.0, 10.0], "spacing_m": 2.0,
                                              "columns": 10}}],
        }, source="bench")
        model = RadioModel(scenario)
        rng = np.random.default_rng(1)
        times = []
        for k in range(max(20, repeats * 10)):
            pts = rng.uniform(0.0, 100.0, (n, 2))
            t0 = time.perf_counter()
            fig = model.link_figures(pts, k)
            for i in range(n):
                model.deliver(i, k, 400, float(fig["prr"][i]))
            times.append(time.perf_counter() - t0)
        med = float(np.median(times)) * 1e3
        base = base or med / n
        print(f"  {n:>4d} agents: {med:7.2f} ms per tick ({med / n * 1e3:6.1f} us per agent, "
              f"x{(med / n) / base:.2f} of the 20-agent cost per agent)")


if __name__ == "__main__":
    raise SystemExit(main())
