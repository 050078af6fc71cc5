"""The typed contracts between a procedure, the runner and the session.

A procedure module (``procedures/<name>.py``) satisfies ``Procedure``: it names itself,
builds the rotation path from the resolved config and makes the processing chain. The
runner drives the path on the table and feeds every IMU batch to the chain, which
satisfies ``Chain``. A procedure that is several runs (compare) is a
``MultiRunProcedure``: ``bench run`` hands it the config and the output directory.

The optional parts of a chain are hooks with a do-nothing default in ``ChainHooks``, so
the runner and the session call them without probing: a chain subclasses ``ChainHooks``
and overrides what it has. mypy checks every procedure module against ``Procedure``
(``procedures/registry.py``).

This module sits below the runner: it imports only the driver interfaces and the path.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from drivers.imu.base import Imu, ImuBatch
from drivers.table.base import Turntable

if TYPE_CHECKING:
    from bench.path import Path
    from drivers.sim.world import World

# What a chain's ``live()`` returns, read by the progress line and the recording: any of
# "phase" (str), "time_s" (float | None), "sigma" and "estimates" ({group: {state:
# value}}), "vel_err_n_mps" ([north, up, east]), "pos_err_m" (float); and, from a chain
# fed on a thread of its own (bench/chain_worker.py), "imu_time_s": the IMU time of the
# last sample it had taken, where the recording logs this state.
LiveState = dict[str, Any]

# The simulated truth at an IMU time: {"c_rn": (3, 3), "inner_deg", "outer_deg", ...},
# or None where the world no longer keeps that time (SimHardware.truth_at_imu_time).
Truth = dict[str, Any]
# The truth at each of an array of IMU times, in one call (SimHardware.truths_at_imu_times)
TruthFn = Callable[[np.ndarray], "list[Truth | None]"]


class Chain(Protocol):
    """The processing of one run: fed IMU batches in time order, any split."""

    needs_truth: bool  # navigates from the simulated truth: refused on hardware
    # IMU times (s) at which a calibration estimate refers to the sensor's bias-instability
    # state (its refers_to): a simulated run keeps the world's state there for the truth
    bias_instants_s: tuple[float, ...]

    def feed(self, batch: ImuBatch) -> None:
        """Process the next samples (only those inside the path)."""

    def live(self) -> LiveState:
        """The current phase and estimates, cheap enough for a few calls a second."""

    def result(self) -> dict[str, Any]:
        """The processing groups of result.json, from what was fed so far."""

    def history(self) -> dict[str, Any]:
        """Time histories for the report's plots ({} when there are none)."""

    def c_rn(self) -> np.ndarray | None:
        """The current attitude C_r^n for the live view, or None."""

    def set_truth(self, truth_fn: TruthFn | None) -> None:
        """Simulated runs: the world's truth, called before the first batch."""

    @property
    def start_truth(self) -> Truth | None:
        """The truth the chain took when its result's attitude was fixed, if any."""


class ChainHooks:
    """Default (do-nothing) hooks of a ``Chain``; a chain overrides what it has."""

    needs_truth: bool = False
    bias_instants_s: tuple[float, ...] = ()

    def history(self) -> dict[str, Any]:
        return {}

    def c_rn(self) -> np.ndarray | None:
        return None

    def set_truth(self, truth_fn: TruthFn | None) -> None:
        return None

    @property
    def start_truth(self) -> Truth | None:
        return None


class Procedure(Protocol):
    """A procedure module: ``NAME`` as typed on the command line, a one-line
    ``DESCRIPTION``, its path and its chain from the resolved config."""

    NAME: str
    DESCRIPTION: str

    def build_path(self, cfg: dict) -> Path: ...

    def make_chain(self, cfg: dict) -> Chain: ...


class MultiRunProcedure(Procedure, Protocol):
    """A procedure made of several runs (``bench run compare``): returns the exit code
    and writes ``out_dir/result.json`` itself."""

    def run(self, cfg: dict, out_dir: FsPath, args: argparse.Namespace) -> int: ...


class ProgressSink(Protocol):
    """The progress line (bench.progress.Progress)."""

    def update(self, t_s: float, live: LiveState | None = None) -> None: ...


class LockstepClock(Protocol):
    """The host side of the simulated sync line (drivers/sim/lockstep.HostClock)."""

    def begin(self) -> None: ...

    def advance(self, host_samples: int) -> None: ...

    def hold_until(self, host_samples: int, at_rest: bool = False) -> None: ...

    def end_samples(self) -> int: ...

    def stalled_samples(self, received_bytes: int) -> int | None: ...

    def let_time_pass(self, samples: int) -> None: ...

    def progress_mark(self) -> tuple[int, int, int]: ...

    def unanswered(self, device: str) -> int: ...


class Hardware(Protocol):
    """What a run is brought up on (bench/simhw.py): the two devices, and on a
    simulated wire run the lockstep clock and the world's truth."""

    imu: Imu
    table: Turntable
    imu_label: str
    host_clock: LockstepClock | None  # simulated wire runs only
    world: World | None  # simulated runs only

    def truth_at_imu_time(self, t_s: float) -> Truth | None:
        """The simulated truth at an IMU time; None on real hardware."""

    def truths_at_imu_times(self, times_s: np.ndarray) -> list[Truth | None]:
        """The same at each of ``times_s``, in one call (a ``TruthFn``)."""

    def keep_bias_at_imu_times(self, times_s: tuple[float, ...]) -> None:
        """Simulated runs: keep the sensor's bias-instability state at these IMU times."""

    def bias_instability_at_imu_time(self, t_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(gyro drift deg/h, accel bias ug) of the bias-instability state at an IMU time
        kept by ``keep_bias_at_imu_times``; None on real hardware or when not kept."""
