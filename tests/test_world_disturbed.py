"""The disturbed-base simulator over a whole 3.3 h run: the fast kernel (phasor sinusoids,
series attitude trig) against exact trig and against the closed-form sway and vibration;
determinism of the bytes however the run is chunked, in one process and across two."""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from bench.nav.attitude import DEG, dcm_from_euler
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World, gauss_legendre

pytestmark = pytest.mark.slow  # end-to-end procedure runs: the full tier

RATE_HZ = 200
RUN_S = 11880.0  # the 3.3 h navigation trial
SEQUENCE = ["A+", "O-", "A+", "O-", "O-", "A+", "O-", "A+",
            "O+", "A-", "O+", "A-", "A-", "O+", "A-", "O+"]
# pi to 40 digits: the closed-form phases are reduced exactly in rationals
PI = Fraction("3.141592653589793238462643383279502884197")


def _disturbed(seed: int = 1, **dist) -> World:
    sim = {"scenario": "disturbed", "seed": seed}
    if dist:
        sim["disturbance"] = dist
    return World(SimSettings.from_config({"sim": sim}))


def _reference(world: World, k: int, x: np.ndarray, wts: np.ndarray):
    """Slot k's increments by the same Gauss-Legendre rule over the exact-trig integrand
    (World.rates_at), for a slot the gimbal profile does not split."""
    ta, tb = k / RATE_HZ, (k + 1) / RATE_HZ
    half, mid = 0.5 * (tb - ta), 0.5 * (ta + tb)
    dth, dv = np.zeros(3), np.zeros(3)
    for xq, wq in zip(x, wts):
        w, f = world.rates_at(mid + half * xq)
        dth += half * wq * w
        dv += half * wq * f
    return dth, dv


def test_increments_match_exact_trig_over_3_3_hours():
    """16-position rotation (180 deg turns at 30 deg/s, 30 s dwells) on the disturbed base
    for 11880 s, stepped in chunks that straddle the phasor re-seeds: increments within
    1e-12 rad and 1e-12 m/s of exact trig at slots across the whole run, at rest and
    turning, and the slot-end truth within 1e-13 / 1e-12 m/s of World.truth_at."""
    world = _disturbed()
    x, wts = gauss_legendre(world.settings.quadrature_nodes)
    total = int(RUN_S * RATE_HZ)
    period = 37 * RATE_HZ  # a 180 deg turn takes 7 s, then 30 s at rest
    rng = np.random.default_rng(0)
    worst = np.zeros(5)  # dtheta rad, dv m/s, C_r^n, vel m/s, turning slots checked
    done = 0
    while done < total:
        if done % period == 0:
            step = SEQUENCE[(done // period) % 16]
            world.move_by(1 if step[0] == "A" else 2, 180.0 if step[1] == "+" else -180.0)
        n = min(3001, period - done % period, total - done)
        # slots inside this chunk (not its first: that one follows a command); the
        # references come from the planned motion before the world steps over them
        ks = sorted({done + 1, done + n - 1, *(done + 1 + rng.integers(0, n - 1, 2))})
        refs = {k: (_reference(world, k, x, wts), world.truth_at((k + 1) / RATE_HZ))
                for k in ks}
        s = world.step(n)
        for k, ((dth, dv), truth) in refs.items():
            i = k - done
            worst[0] = max(worst[0], np.abs(s.true_dtheta_rad[i] - dth).max())
            worst[1] = max(worst[1], np.abs(s.true_dv_mps[i] - dv).max())
            worst[2] = max(worst[2], np.abs(s.c_rn[i] - truth.c_rn).max())
            worst[3] = max(worst[3], np.abs(s.vel_n[i] - truth.vel_n).max())
            worst[4] += abs(dth[1]) > 1e-3  # the inner axis turning (30 deg/s * 5 ms)
        done += n
    assert done == total and s.time_s[-1] == pytest.approx(RUN_S)
    assert worst[4] > 50, "too few slots checked while turning"
    assert worst[0] < 1e-12 and worst[1] < 1e-12, worst
    assert worst[2] < 1e-13 and worst[3] < 1e-12, worst


def _sin_cos(omega: float, phase: float, t: Fraction) -> tuple[float, float]:
    """sin, cos(omega t + phase) with the phase reduced exactly (omega, phase as floats)."""
    arg = Fraction(omega) * t + Fraction(phase)
    red = float(arg - 2 * PI * round(arg / (2 * PI)))
    return math.sin(red), math.cos(red)


def test_truth_after_3_3_hours_is_the_closed_form_sway_and_vibration():
    """At the end of an 11880 s run (gimbal at rest) C_r^n is C_b^n of the sinusoidal
    sway and vel_n is the lever arm's w_nb x L plus the vibration sum, evaluated in exact
    rationals from the seeded draws (World's documented order): no phasor drift."""
    world = _disturbed(seed=5)
    s = world.settings
    rng = np.random.default_rng(5)
    sway_ph = rng.uniform(0.0, 2.0 * math.pi, 3)
    nc = s.vibration_components
    freq_hz = rng.uniform(*s.vibration_band_hz, 3 * nc)
    weight = rng.uniform(0.5, 1.5, 3 * nc)
    vib_ph = rng.uniform(0.0, 2.0 * math.pi, 3 * nc)
    vel_amp = s.vibration_rms_mps * math.sqrt(2.0) * weight / np.linalg.norm(weight)
    amp = np.asarray(s.sway_amplitude_deg) * DEG  # roll, pitch, yaw
    om = 2.0 * math.pi / np.asarray(s.sway_period_s)
    lever = np.asarray(s.lever_arm_m)
    total = int(RUN_S * RATE_HZ)
    while world.sample_index < total - 200:
        world.step(min(100_000, total - 200 - world.sample_index))
    last = world.step(200)  # the last second: three re-seeds, 200 slot ends
    worst_c = worst_v = 0.0
    for i in range(0, 200, 3):
        t = Fraction(int(last.index[i]) + 1, RATE_HZ)
        sc = [_sin_cos(om[a], sway_ph[a], t) for a in range(3)]
        r, p, h = (s.roll_deg * DEG + amp[0] * sc[0][0], s.pitch_deg * DEG + amp[1] * sc[1][0],
                   s.heading_deg * DEG + amp[2] * sc[2][0])
        rd, pd, hd = (amp[a] * om[a] * sc[a][1] for a in range(3))
        c_bn = dcm_from_euler(h, p, r)
        w_nb = np.array([rd - hd * math.sin(p),
                         -hd * math.cos(p) * math.cos(r) + pd * math.sin(r),
                         hd * math.cos(p) * math.sin(r) + pd * math.cos(r)])
        vel = c_bn @ np.cross(w_nb, lever)
        for j in range(3 * nc):  # rows axis * nc + component, axes N, U, E
            vel[j // nc] += vel_amp[j] * _sin_cos(2.0 * math.pi * freq_hz[j], vib_ph[j], t)[1]
        worst_c = max(worst_c, np.abs(last.c_rn[i] - c_bn).max())
        worst_v = max(worst_v, np.abs(last.vel_n[i] - vel).max())
    assert np.abs(last.vel_n).max() > 1e-4  # the base really moves
    assert worst_c < 2e-14, worst_c
    assert worst_v < 5e-13, worst_v


def _run_bytes(seed: int, chunks: list[int]) -> bytes:
    """All outputs of a disturbed run with turns commanded at slot 1640, as bytes."""
    world = _disturbed(seed)
    parts = []
    for n in chunks:
        if world.sample_index == 1640:
            world.move_by(1, 90.0)
            world.set_mode(2, "Rate")
            world.set_rate(2, -10.0)
        parts.append(world.step(n))
    keys = ("dtheta_rad", "dv_mps", "true_dtheta_rad", "true_dv_mps", "c_rn", "inner_deg",
            "outer_deg", "vel_n", "lat_rad", "lon_rad", "height_m")
    return b"".join(np.concatenate([getattr(p, k) for p in parts]).tobytes() for k in keys)


CHUNKS_A = [640, 1000, 1360]
CHUNKS_B = [1, 63, 64, 65, 447, 1000, 1, 127, 129, 1103]  # across the re-seeds (64)


def test_same_seed_same_bytes_however_chunked():
    a = _run_bytes(7, CHUNKS_A)
    assert sum(CHUNKS_A) == sum(CHUNKS_B) and sum(CHUNKS_B[:6]) == 1640
    assert _run_bytes(7, CHUNKS_B) == a
    assert _run_bytes(7, CHUNKS_A) == a
    assert _run_bytes(8, CHUNKS_A) != a


def test_same_bytes_in_another_process():
    code = (f"import hashlib, sys; sys.path.insert(0, {str(Path(__file__).parent)!r});"
            "from test_world_disturbed import _run_bytes, CHUNKS_B;"
            "print(hashlib.sha256(_run_bytes(7, CHUNKS_B)).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=300)
    assert out.stdout.strip() == hashlib.sha256(_run_bytes(7, CHUNKS_A)).hexdigest()


@pytest.mark.parametrize("sway_deg", [20.0, 0.0])
def test_large_sway_and_vibration_alone_match_exact_trig(sway_deg):
    """Sway beyond the series' range (libm attitude trig) and a vibrating base without
    sway or lever arm: the increments still match exact trig; the slots split by the
    turn's breakpoints are exact-trig themselves and match the split quadrature."""
    world = _disturbed(sway_amplitude_deg={"roll": sway_deg, "pitch": sway_deg / 2,
                                           "yaw": sway_deg / 3},
                       lever_arm_m=[0.0, 0.3 if sway_deg else 0.0, 0.0])
    x, wts = gauss_legendre(world.settings.quadrature_nodes)
    for _ in range(10):  # 1.4 h in: large phases
        world.step(100_000)
    world.step(37)
    world.set_limits(1, 30.0, 7.0)
    world.move_by(1, 360.0)  # the ramp ends at 30/7 s: inside a slot
    k0 = world.sample_index
    ks = [k0 + 1, k0 + 300, k0 + 856, k0 + 857, k0 + 858, k0 + 2000]
    refs = {k: _reference(world, k, x, wts) for k in ks}
    t_bp = k0 / RATE_HZ + 30.0 / 7.0
    kb = int(t_bp * RATE_HZ)
    assert kb in refs and kb / RATE_HZ < t_bp < (kb + 1) / RATE_HZ
    split = [0.5 * (b - a) * sum(wq * np.concatenate(world.rates_at(0.5 * (a + b)
                                                                     + 0.5 * (b - a) * xq))
                                 for xq, wq in zip(x, wts))
             for a, b in ((kb / RATE_HZ, t_bp), (t_bp, (kb + 1) / RATE_HZ))]
    s = world.step(2001)
    for k, (dth, dv) in refs.items():
        if k == kb:
            dth, dv = (split[0] + split[1])[:3], (split[0] + split[1])[3:]
        assert np.abs(s.true_dtheta_rad[k - k0] - dth).max() < 1e-12, k
        assert np.abs(s.true_dv_mps[k - k0] - dv).max() < 1e-12, k
