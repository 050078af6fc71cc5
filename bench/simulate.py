"""Run a procedure's path on the simulated world directly (no runner, no wire) and
judge its chain against the world's truth.

Shared by the chain tests and benchmarks/: the world executes the path's moves at the
sample boundary at or after each step's time, exactly as the runner would. Also the
timed ``bench run`` repeats of the wall-time benchmarks (``timed_runs``).
"""

from __future__ import annotations

import math

import numpy as np

from bench.contracts import Procedure
from bench.nav.earth import UG_MPS2
from bench.nav.imu_errors import DEG_H
from bench.path import Path
from bench.settings import Config, resolve
from drivers.imu.base import ImuBatch
from drivers.sim.scenario import SimSettings
from drivers.sim.world import SimSamples, World


def resolved_cfg(scenario: str = "paper", **over: dict) -> Config:
    """A resolved config: the scenario over the defaults, then the given sections."""
    return resolve({**over, "sim": {**over.get("sim", {}), "scenario": scenario}}, sim=True)


class _Stepper:
    """Advances the world to sample boundaries, keeping the parts and bias snapshots."""

    def __init__(self, world: World, snap_k: list[int]) -> None:
        self.world, self.snap_k = world, sorted(snap_k)
        self.parts: list[SimSamples] = []
        self.snaps: dict[int, np.ndarray] = {}

    def to(self, k: int) -> None:
        for ks in self.snap_k:
            if self.world.sample_index < ks <= k:
                self.parts.append(self.world.step(ks - self.world.sample_index))
                self.snaps[ks] = self.world._sensor.gm.copy()  # the sim's Gauss-Markov bias state
        if k > self.world.sample_index:
            self.parts.append(self.world.step(k - self.world.sample_index))


def run_path(cfg: dict, path: Path, snap_s: tuple[float, ...] = ()
             ) -> tuple[ImuBatch, World, np.ndarray]:
    """Drive the path on a World built from cfg: all samples of its duration, the world,
    and the true C_r^n at each sample end (n, 3, 3).

    ``snap_s``: times at which the true time-varying (Gauss-Markov) gyro drift and
    accelerometer bias are kept, as ``world.bias_snapshots[t] = (drift deg/h (3,),
    bias ug (3,))`` on top of the constant errors of the settings.
    """
    world = World(SimSettings.from_config(cfg))
    rate = world.rate_hz
    n_total = int(round(path.duration_s * rate))
    snap_k = {t: int(round(t * rate)) for t in snap_s}
    st = _Stepper(world, list(snap_k.values()))
    for axis in (1, 2):
        world.enable(axis)
    for step in path.steps:
        st.to(min(int(math.ceil(step.at_s * rate - 1e-9)), n_total))
        world.set_limits(int(step.axis), step.max_rate_deg_s, step.max_accel_deg_s2)
        if step.command == "move_by":
            world.move_by(int(step.axis), step.value_deg)
        else:
            world.move_to(int(step.axis), step.value_deg)
    st.to(n_total)
    world.bias_snapshots = {t: (st.snaps[k][:3] / DEG_H,  # type: ignore[attr-defined]
                                st.snaps[k][3:] / UG_MPS2)
                            for t, k in snap_k.items()}
    parts = st.parts
    index = np.concatenate([p.index for p in parts])
    th = np.concatenate([p.dtheta_rad for p in parts])
    dv = np.concatenate([p.dv_mps for p in parts])
    n = index.size
    batch = ImuBatch(index, th, dv, np.full(n, 0x77, np.uint8), index.copy(), np.zeros(n), rate)
    return batch, world, np.concatenate([p.c_rn for p in parts])


def process(module: Procedure, batch: ImuBatch, cfg: dict) -> dict:
    """A procedure's chain fed every sample at once: its result."""
    chain = module.make_chain(cfg)
    chain.feed(batch)
    return chain.result()


CAL_GROUPS = ("accel_bias_ug", "gyro_scale_factor_ppm", "gyro_misalignment_arcsec",
              "gyro_drift_deg_h", "accel_scale_factor_ppm", "accel_misalignment_arcsec")
ANGLES = ("heading_arcsec", "pitch_arcsec", "roll_arcsec")


def chain_errors(module, cfg: dict) -> tuple[dict[str, float], dict[str, float]]:
    """One run of a chain module on the World: (error, 1-sigma) per calibrated parameter
    (``group.axis``) and attitude angle (``alignment.heading_arcsec`` ...).

    Truth: the constant errors of the settings, plus, for the drift and the accelerometer
    bias (time-varying in noisy scenarios), the World's Gauss-Markov part at the end of the
    calibration, where the filter's estimate is taken; the true C_r^n at the last sample.
    """
    from bench.nav.attitude import euler_difference_arcsec

    path = module.build_path(cfg)
    switch_s = next((end for _, end, ph in path.phases if ph == "calibration"),
                    path.duration_s)
    batch, world, c_rn = run_path(cfg, path, snap_s=(switch_s,))
    chain = module.make_chain(cfg)
    chain.feed(batch)
    res = chain.result()
    truth = world.settings.errors.to_dict()
    drift_gm, bias_gm = world.bias_snapshots[switch_s]  # type: ignore[attr-defined]
    err, sig = {}, {}
    cal = res.get("calibration")
    if cal is not None:
        for g in CAL_GROUPS:
            for i, (k, v) in enumerate(cal[g].items()):
                extra = {"gyro_drift_deg_h": drift_gm, "accel_bias_ug": bias_gm}.get(g)
                err[f"{g}.{k}"] = v - truth[g][k] - (extra[i] if extra is not None else 0.0)
                sig[f"{g}.{k}"] = cal["sigma"][g][k]
    att = euler_difference_arcsec(chain.c_rn(), c_rn[-1])
    for i, k in enumerate(ANGLES):
        err[f"alignment.{k}"] = float(att[i])
        sig[f"alignment.{k}"] = float(res["alignment"]["sigma"][k])
    return err, sig


def mc_table(module, scenario: str, seeds, **over: dict) -> dict[str, dict[str, float]]:
    """Monte Carlo over seeds: RMS error, mean 1-sigma and their ratio per quantity."""
    errs: dict[str, list[float]] = {}
    sigs: dict[str, list[float]] = {}
    for seed in seeds:
        sim = {**over.get("sim", {}), "seed": int(seed)}
        cfg = resolved_cfg(scenario, **{**over, "sim": sim})
        e, s = chain_errors(module, cfg)
        for k in e:
            errs.setdefault(k, []).append(e[k])
            sigs.setdefault(k, []).append(s[k])
    out = {}
    for k in errs:
        rms = float(np.sqrt(np.mean(np.square(errs[k]))))
        sigma = float(np.mean(sigs[k]))
        out[k] = {"rms_error": rms, "mean_sigma": sigma, "rms_over_sigma": rms / sigma,
                  "mean_error": float(np.mean(errs[k]))}
    return out


def timed_runs(procedure: str, args: list[str], repeats: int
               ) -> tuple[list[float], list[int], dict]:
    """``bench run <procedure> --sim -q`` ``repeats`` times in a subprocess: the wall
    times, the exit codes and the last run's result.json ({"status": "no result",
    "reason": ...} when it wrote none)."""
    import json
    import subprocess
    import sys
    import tempfile
    import time
    from pathlib import Path as FsPath

    walls, codes, res = [], [], {}
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as out:
            cmd = [sys.executable, "-m", "bench", "run", procedure, "--sim", "-q", "--out",
                   out, *args]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True)
            walls.append(time.perf_counter() - t0)
            codes.append(p.returncode)
            try:
                res = json.loads((FsPath(out) / "result.json").read_text())
            except (OSError, ValueError):
                res = {"status": "no result", "reason": p.stderr.strip()[-300:]}
    return walls, codes, res


def repeats_arg(argv: list[str], default: int = 3) -> tuple[int, list[str]]:
    """(N of ``--repeats N``, the other arguments)."""
    args = list(argv)
    if "--repeats" in args:
        i = args.index("--repeats")
        n = int(args[i + 1])
        del args[i:i + 2]
        return n, args
    return default, args

