"""nav-trial: pure inertial navigation under 16-position modulation, after an alignment.

The path is the alignment path (self-calibration by default, or rotation-alignment)
followed by the 16-position modulation repeated for ``nav.duration_s``; with
``alignment = "result-dir"`` it is the modulation alone, starting from the alignment
stored in ``alignment_dir``/result.json. The chain is a composite: the alignment chain
takes the samples up to the end of its path, then its result starts the navigation:

- attitude: C_r^n = C_b^n(heading, pitch, roll of the alignment) C_r^b(gimbal angles
  at that instant, from the path; both alignment paths end at rest);
- sensor errors: ImuErrors from the result's ``compensation`` group, applied to every
  increment (exact inverse of the error model) before navigating;
- position: the site; velocity zero; height held.

Errors are against the truth: ``truth_fn`` when the runner sets it (simulation: the
World's truth), else zero velocity and the start position (the bench does not travel).
Processing is in fixed blocks of samples counted from the start of navigation, so the
result does not depend on how the samples were batched.
"""

from __future__ import annotations

import importlib
import json
import math
from pathlib import Path as FsPath
from typing import TypedDict

import numpy as np

from bench import pathfile
from bench.contracts import ChainHooks, TruthFn
from bench.errors import ConfigError
from bench.nav.attitude import DEG, dcm_from_euler, euler_from_dcm
from bench.nav.imu_errors import ImuErrors
from bench.path import Path, Step
from bench.settings import of
from bench.settings.procedures import NavTrial as NavTrialSettings
from drivers.imu.base import ImuBatch
from procedures import modulation
from procedures.nav_trial_navigation import NavigationChain

NAME = "nav-trial"
DESCRIPTION = "16-position rotation-modulated navigation after an alignment (paper Table 6)"
SETTINGS = NavTrialSettings  # [procedure.nav-trial]; nav.duration_s and nav.scheme too
MODULATION_KEYS = ("turn_s", "dwell_s", "accel_deg_s2")
ALIGN_MODULES = {"self-calibration": "procedures.self_calibration",
                 "rotation-alignment": "procedures.rotation_alignment",
                 "truth": "procedures.self_calibration"}  # truth: the same data window
# the navigation history's label (the report's legend and colour, as in compare)
NAV_LABELS = {"self-calibration": "self_calibration", "rotation-alignment": "rotation_alignment",
              "truth": "truth_alignment", "result-dir": "stored_alignment"}


class TrialSettings(TypedDict):
    """[procedure.nav-trial] with the trial's length and scheme from [nav]."""

    alignment: str
    alignment_dir: str
    truth_heading_offset_arcsec: float
    turn_s: float
    dwell_s: float
    accel_deg_s2: float
    record_s: float
    path_file: str
    duration_s: float
    scheme: str


def settings(cfg: object) -> TrialSettings:
    """This procedure's validated settings, plus nav.duration_s / scheme."""
    s = of(cfg)
    own = s.procedure.nav_trial
    return TrialSettings(alignment=own.alignment, alignment_dir=own.alignment_dir,
                         truth_heading_offset_arcsec=own.truth_heading_offset_arcsec,
                         turn_s=own.turn_s, dwell_s=own.dwell_s,
                         accel_deg_s2=own.accel_deg_s2, record_s=own.record_s,
                         path_file=own.path_file, duration_s=s.nav.duration_s,
                         scheme=s.nav.scheme)


def _default(key: str) -> object:
    return SETTINGS.model_fields[key].default


def _alignment_module(name: str):
    return importlib.import_module(ALIGN_MODULES[name])


def load_alignment_result(run_dir: str) -> dict:
    """The result.json of a stored alignment run; ConfigError naming what is missing."""
    f = FsPath(run_dir) / "result.json"
    try:
        res = json.loads(f.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"procedure.{NAME}.alignment_dir: cannot read {f}: {exc}") from None
    for group in ("alignment", "compensation"):
        if group not in res:
            raise ConfigError(f"{f}: no {group!r} group; expected the result of "
                              "self-calibration or rotation-alignment")
    return res


def _home_steps(at_s: float, start_deg: tuple[float, float],
                s: TrialSettings) -> tuple[list[Step], float]:
    """Moves taking each axis to the nearest multiple of 180 deg; returns steps, end time."""
    steps, end = [], at_s
    rate = modulation.turn_rate_deg_s(s["turn_s"], s["accel_deg_s2"])
    for axis, angle in zip((modulation.Axis.INNER, modulation.Axis.OUTER), start_deg):
        d = round(angle / 180.0) * 180.0 - angle
        if abs(d) > 1e-9:
            step = Step(end, axis, "move_by", d, rate, s["accel_deg_s2"])
            steps.append(step)
            end += step.duration_s()
    return steps, end


def build_path(cfg: object) -> Path:
    """Alignment path (unless result-dir), homing, then the modulation for nav.duration_s."""
    cfg = of(cfg)
    s = settings(cfg)
    steps: list[Step] = []
    phases: list[tuple[float, float, str]] = []
    t0, start = 0.0, (0.0, 0.0)
    if s["alignment"] != "result-dir":
        align = _alignment_module(s["alignment"]).build_path(cfg)
        steps += list(align.steps)
        phases += list(align.phases)
        t0, start = align.duration_s, align.final_angles_deg()
    home, t_mod = _home_steps(t0, start, s)
    steps += home
    inner0 = round(start[0] / 180.0) * 180.0
    steps += _modulation_steps(cfg, s, t_mod, t0 + s["duration_s"] - t_mod, inner0)
    phases.append((t0, t0 + s["duration_s"], f"navigation ({s['scheme']} 16-position)"))
    return Path(NAME, t0 + s["duration_s"], steps, phases)


def modulation_cycle(cfg: object, generator_only: bool = False) -> Path:
    """One cycle of the modulation: ``path_file``, the shipped cycle of nav.scheme when
    the turn settings have their defaults, else (or with generator_only) the generator's
    cycle."""
    s = settings(cfg)

    def generate(_cfg: object) -> Path:
        period = s["dwell_s"] + s["turn_s"]
        return modulation.modulation_path(s["scheme"], duration_s=16 * period,
                                          turn_s=s["turn_s"], dwell_s=s["dwell_s"],
                                          accel_deg_s2=s["accel_deg_s2"])

    if generator_only:
        return generate(cfg)
    return pathfile.path_for(cfg, NAME, f"modulation-{s['scheme']}.toml", generate,
                             {k: _default(k) for k in MODULATION_KEYS})


def _modulation_steps(cfg: object, s: TrialSettings, start_s: float, duration_s: float,
                      inner0_deg: float) -> list[Step]:
    """The modulation from ``start_s`` for ``duration_s``: the cycle repeated (whole
    moves only), or the generator's own repetition when the settings are changed or
    the inner axis starts at an odd multiple of 180 deg (the outer turns' motor signs
    follow it)."""
    given = pathfile.section(cfg, NAME)
    changed = any(pathfile.differs(given[k], _default(k))
                  for k in MODULATION_KEYS)
    if not s["path_file"] and (changed or round(inner0_deg / 180.0) % 2):
        return modulation.modulation_path(
            s["scheme"], duration_s=duration_s, turn_s=s["turn_s"], dwell_s=s["dwell_s"],
            accel_deg_s2=s["accel_deg_s2"], start_s=start_s,
            start_inner_deg=inner0_deg).steps
    return pathfile.repeat(modulation_cycle(cfg), start_s, duration_s)


def site_position(cfg: object) -> tuple[float, float, float]:
    """(lat rad, lon rad, height m) of the site."""
    site = of(cfg).site
    return site.latitude_deg * DEG, site.longitude_deg * DEG, site.height_m


def start_attitude(alignment: dict) -> np.ndarray:
    """C_r^n at the end of the alignment: the alignment chains report the heading, pitch
    and roll of the sensor block (C_r^n) at the last sample, whatever the gimbal angles
    (on the wire the last move may still be under way when the path's time is up)."""
    return dcm_from_euler(alignment["heading_deg"] * DEG, alignment["pitch_deg"] * DEG,
                          alignment["roll_deg"] * DEG)


class TrialChain(ChainHooks):
    """Alignment chain up to the end of its path, then the navigation chain."""

    def __init__(self, cfg: object, truth_fn: TruthFn | None = None) -> None:
        cfg = of(cfg)
        self.cfg = cfg
        self.s = settings(cfg)
        self.path = build_path(cfg)
        self.rate_hz = float(of(cfg).imu.rate_hz)
        self.truth_fn = truth_fn
        self.align_chain = None
        self.align_result: dict | None = None
        self.needs_truth = self.s["alignment"] == "truth"  # the session refuses hardware
        self.nav: NavigationChain | None = None
        if self.s["alignment"] == "result-dir":
            self.align_end_s, self.align_end_deg = 0.0, (0.0, 0.0)
            self._start_navigation(load_alignment_result(self.s["alignment_dir"]))
        else:
            module = _alignment_module(self.s["alignment"])
            align_path = module.build_path(cfg)
            self.align_end_s = align_path.duration_s
            self.align_end_deg = align_path.final_angles_deg()
            if self.needs_truth:
                self._true_compensation = truth_compensation(cfg)
            else:
                self.align_chain = module.make_chain(cfg)
        self.align_end_index = int(round(self.align_end_s * self.rate_hz))

    def _start_navigation(self, align_result: dict) -> None:
        self.align_result = align_result
        comp = ImuErrors.from_config(align_result["compensation"])
        c_rn = start_attitude(align_result["alignment"])
        self.nav = NavigationChain(c_rn, comp, site_position(self.cfg), self.align_end_s,
                                   self.rate_hz, self.path, self.s["record_s"], self.truth_fn)

    @property
    def start_truth(self) -> dict | None:
        """The simulated truth at the start of navigation (what the alignment reports)."""
        return self.nav.start_truth if self.nav is not None else None

    def set_truth(self, truth_fn: TruthFn | None) -> None:
        """The runner hands the simulated World's truth here (before feeding)."""
        self.truth_fn = truth_fn
        if self.nav is not None:
            self.nav.truth_fn = truth_fn

    def feed(self, batch: ImuBatch) -> None:
        if self.nav is None:
            cut = int(np.searchsorted(batch.index, self.align_end_index))  # slots increase
            if cut and self.align_chain is not None:
                self.align_chain.feed(batch if cut == len(batch) else batch.select(slice(0, cut)))
            if cut == len(batch):
                return
            self._start_navigation(self.align_chain.result() if self.align_chain is not None
                                   else self._truth_alignment())
            batch = batch.select(slice(cut, None))
        assert self.nav is not None  # started just above
        self.nav.feed(batch)

    def _truth_alignment(self) -> dict:
        """The "truth" alignment: the simulated World's attitude at the end of the
        alignment path (its heading plus ``truth_heading_offset_arcsec``) and its sensor
        errors, so the trial shows the noise floor, or what a heading error alone costs."""
        tr = self.truth_fn(np.array([self.align_end_s]))[0] if self.truth_fn is not None \
            else None
        if tr is None or "c_rn" not in tr:
            raise ConfigError(f"procedure.{NAME}.alignment=truth needs the simulated truth "
                              f"at IMU time {self.align_end_s:g} s: run with --sim")
        h, p, r = euler_from_dcm(np.asarray(tr["c_rn"]))
        heading_deg = math.degrees(h) + self.s["truth_heading_offset_arcsec"] / 3600.0
        return {"alignment": {"heading_deg": heading_deg, "pitch_deg": math.degrees(p),
                              "roll_deg": math.degrees(r), "source": "truth"},
                "compensation": self._true_compensation}

    def live(self) -> dict:
        if self.nav is None:
            if self.align_chain is None:
                return {"phase": "alignment (truth: no processing)"}
            return {"phase": "alignment", **self.align_chain.live()}
        return self.nav.live()

    def result(self) -> dict:
        if self.nav is None:  # the run ended during the alignment
            return dict(self.align_chain.result()) if self.align_chain is not None else {}
        out = {k: v for k, v in (self.align_result or {}).items()
               if k in ("calibration", "alignment", "compensation")}
        out.update(self.nav.result())
        return out

    def history(self) -> dict:
        out: dict = {}
        if self.align_chain is not None:
            h = self.align_chain.history()
            if isinstance(h, dict):
                out.update(h if "time_s" not in h else {"alignment": h})
        if self.nav is not None:  # the report's velocity-error figure, named by alignment
            out[NAV_LABELS.get(self.s["alignment"], "navigation")] = self.nav.history()
        return out


def truth_compensation(cfg: object) -> dict:
    """The simulated sensor's static errors (``[sim.imu_errors]``) as a compensation."""
    errors = of(cfg).sim.imu_errors.model_dump()
    return ImuErrors.from_config(errors).to_dict()  # the result.json form of the others


def make_chain(cfg: object) -> TrialChain:
    return TrialChain(cfg)


def process(batch: ImuBatch, cfg: object, truth_fn: TruthFn | None = None) -> dict:
    """Feed everything at once; the result groups."""
    chain = TrialChain(cfg, truth_fn)
    chain.feed(batch)
    return chain.result()
