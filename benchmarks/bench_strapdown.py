"""Strapdown throughput, forward and reverse, on a 3.3 h 200 Hz rotating case; prints JSON.

Increments are synthesised in closed form (both gimbal axes turning at constant rate,
midpoint rate times dt): throughput does not depend on their exactness. Reports the
first-call time (compile or numba cache load) and the median samples/s over repeats.

    .venv/bin/python benchmarks/bench_strapdown.py [--repeats 5] [--hours 3.3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np


def synthesize(hours: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Increments of an IMU on a dual-axis gimbal (inner 6, outer 4 deg/s), static base."""
    from bench.nav.attitude import DEG
    from bench.nav.earth import earth_rate_n, gravity_n

    n = int(round(hours * 3600 * rate_hz))
    dt = 1.0 / rate_hz
    t = (np.arange(n) + 0.5) * dt
    w1, w2 = 6 * DEG, 4 * DEG
    inner, outer = w1 * t, w2 * t
    ci, si, co, so = np.cos(inner), np.sin(inner), np.cos(outer), np.sin(outer)
    lat = 39.9 * DEG

    def to_r(v: np.ndarray) -> np.ndarray:   # C_b^r v = R_y(-inner) R_x(-outer) v
        x, y, z = v
        y1, z1 = co * y + so * z, -so * y + co * z
        return np.stack([ci * x - si * z1, y1 * np.ones_like(ci), si * x + ci * z1], -1)

    w_r = to_r(earth_rate_n(lat)) + np.stack([w2 * ci, np.full(n, w1), w2 * si], -1)
    f_r = to_r(-gravity_n(lat, 50.0))
    return np.ascontiguousarray(w_r * dt), np.ascontiguousarray(f_r * dt)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--hours", type=float, default=3.3)
    p.add_argument("--rate-hz", type=float, default=200.0)
    p.add_argument("--record-every", type=int, default=200)
    args = p.parse_args()

    t0 = time.perf_counter()
    from bench.nav.attitude import DEG
    from bench.nav.strapdown import NavState, navigate
    import_s = time.perf_counter() - t0

    small = np.zeros((10, 3))
    st = NavState.at_rest(np.eye(3), 39.9 * DEG, 116.4 * DEG, 50.0)
    t0 = time.perf_counter()
    navigate(st, small, small, args.rate_hz)
    first_call_s = time.perf_counter() - t0

    dth, dv = synthesize(args.hours, args.rate_hz)
    n = dth.shape[0]
    result = {"case": f"{args.hours} h at {args.rate_hz:g} Hz, both axes turning",
              "samples": n, "record_every": args.record_every,
              "import_s": round(import_s, 4), "first_call_s": round(first_call_s, 4)}
    for name, reverse in (("forward", False), ("reverse", True)):
        rates = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            navigate(st, dth, dv, args.rate_hz, reverse=reverse,
                     record_every=args.record_every)
            rates.append(n / (time.perf_counter() - t0))
        result[f"{name}_samples_per_s_median"] = round(statistics.median(rates))
        result[f"{name}_samples_per_s_all"] = [round(r) for r in rates]
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
