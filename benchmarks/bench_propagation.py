"""The alignment chain's covariance step, P <- Phi P Phi^T + Q t, against the same step
as three dense products (the textbook form, compiled here), in one process; prints JSON.

The filters are the chains' own: self-calibration's first and fine filters on the paper
and the disturbed scenarios (their states, noise and shaping dynamics), with F built
from a filter step of a turning IMU (``build_f``). Both forms run interleaved, each a
median of ``--repeats`` batches of ``--steps`` steps; they agree to rounding
(tests/test_kalman.py).

    python benchmarks/bench_propagation.py [--repeats 9] [--steps 4000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from _common import cpu_model
from numba import njit

from bench.nav import _chain_f as cf
from bench.nav._chain_loop import nonzeros, scaled_ft
from bench.simulate import resolved_cfg
from procedures import self_calibration
from procedures.chain_filter import SCALE


@njit(cache=True, nogil=True)
def _dense(steps: int, p: np.ndarray, ft: np.ndarray, q: np.ndarray, t_s: float) -> None:
    n = p.shape[0]
    for _ in range(steps):
        phi = np.eye(n) + ft + 0.5 * (ft @ ft)
        pn = phi @ p @ phi.T
        for a in range(n):
            for b in range(n):
                p[a, b] = 0.5 * ((pn[a, b] + q[a, b] * t_s) + (pn[b, a] + q[b, a] * t_s))


@njit(cache=True, nogil=True)
def _sparse(steps: int, p: np.ndarray, ft: np.ndarray, q: np.ndarray, t_s: float) -> None:
    for _ in range(steps):
        cf.propagate_covariance(p, ft, q, t_s)


def _case(scenario: str, fine: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(P0, F t, Q, t) of one filter of self-calibration's chain on ``scenario``."""
    chain = self_calibration.make_chain(resolved_cfg(scenario))
    fm = chain.model
    idx = fm.fine_idx if fine else fm.first_idx
    p0 = fm.initial_p(idx)
    q, f_ext = fm.q[np.ix_(idx, idx)], fm.f_ext[np.ix_(idx, idx)]
    t_s = fm.step_n * fm.dt
    acc = np.zeros((3, 19))
    for k in range(fm.step_n):  # a filter step of a turning IMU
        ang = 0.1 * k
        c = np.array([[np.cos(ang), 0.0, np.sin(ang)], [0.0, 1.0, 0.0],
                      [-np.sin(ang), 0.0, np.cos(ang)]])
        cf._accumulate(acc, c, 1e-4, 5e-4, -2e-4, 1e-4, 0.049, -2e-4, fm.dt)
    acc[:, 18] = [1e-4, 9.8 * t_s, -2e-4]
    s = np.zeros(10)
    s[0], s[7], s[9] = 1.0, 0.7, 50.0
    f_ext = np.ascontiguousarray(f_ext)
    ft = scaled_ft(cf.build_f(s, acc, t_s, 1.0), idx, SCALE, f_ext, nonzeros(f_ext), t_s)
    return p0, ft, q, t_s


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    out: dict = {"benchmark": "covariance propagation", "cpu_model": cpu_model(),
                 "repeats": args.repeats, "steps": args.steps, "cases": {}}
    for scenario in ("paper", "disturbed"):
        for fine in (False, True):
            p0, ft, q, t_s = _case(scenario, fine)
            times: dict[str, list[float]] = {"dense": [], "sparse": []}
            for fn in (_dense, _sparse):
                fn(1, p0.copy(), ft, q, t_s)  # compile or load
            for _ in range(args.repeats):
                for name, fn in (("dense", _dense), ("sparse", _sparse)):
                    p = p0.copy()
                    t0 = time.perf_counter()
                    fn(args.steps, p, ft, q, t_s)
                    times[name].append((time.perf_counter() - t0) / args.steps)
            med = {k: statistics.median(v) for k, v in times.items()}
            out["cases"][f"{scenario} {'fine' if fine else 'first'}"] = {
                "states": int(p0.shape[0]),
                "rows_with_dynamics": int(np.count_nonzero(np.any(ft != 0.0, axis=1))),
                "dense_us": med["dense"] * 1e6, "sparse_us": med["sparse"] * 1e6,
                "sparse_over_dense": med["sparse"] / med["dense"]}
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
