"""The sections ``[site]``, ``[imu]``, ``[table]``, ``[nav]`` and ``[sim.*]`` (cli.md).

Each key once: default, range, unit, help. The defaults are the ``paper`` scenario's
(conventions.md): a scenario file states only what differs.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field, model_validator
from pydantic_core import PydanticCustomError

from bench.nav.imu_errors import PAPER_ERRORS
from bench.settings._types import LOW_HIGH, XYZ, Components3, Section, Travel, key
from bench.table_limits import MAX_ACCEL_DEG_S2, MAX_RATE_DEG_S, MIN_ACCEL_DEG_S2, MIN_RATE_DEG_S
from drivers.errors import UsageError
from drivers.imu.rates import DISCRETE_HZ, RANGE_HZ, rate_problem
from drivers.table.base import MAX_WATCHDOG_S, MIN_WATCHDOG_S, check_watchdog_s

NEVER = -1.0  # fault times: a negative time means "never"


class Site(Section):
    """Where the bench stands (WGS-84)."""

    latitude_deg: float = key(39.9, "site latitude (the navigation equations are singular "
                              "at the poles)", "deg", ge=-89.9, le=89.9)
    longitude_deg: float = key(116.4, "site longitude", "deg", ge=-180.0, le=360.0)
    height_m: float = key(50.0, "site height above the ellipsoid", "m", ge=-1000.0,
                          le=10000.0)


class Imu(Section):
    """The inertial measurement unit and its link."""

    backend: Literal["serial", "can"] = key("serial", "transport of the IMU")
    protocol: Literal["kvh1750", "stim300", "can-imu"] = key("kvh1750", "wire protocol")
    port: str = key("/dev/ttyUSB0", "serial URL (pyserial) or can://interface/channel")
    baudrate: int = key(921600, "serial baud rate", "baud", ge=1200, le=16_000_000)
    rate_hz: int = key(200, "sample rate; " + "; ".join(
        f"{name} only {', '.join(map(str, rates))}" for name, rates in DISCRETE_HZ.items()),
        "Hz", ge=RANGE_HZ[0], le=RANGE_HZ[1])
    silence_s: float = key(0.5, "longest wait for a byte before a fault", "s", ge=0.05,
                           le=10.0)
    max_lost_fraction: float = key(0.001, "lost samples allowed, as a fraction of the "
                                   "slots so far", ge=0.0, le=1.0)
    max_lost_samples: int = key(20, "lost samples always tolerated", ge=0, le=10_000_000)

    @model_validator(mode="after")
    def _rate_of_protocol(self) -> Imu:
        """kvh1750 runs at a few rates only (drivers/imu/rates.py): refused here, not
        when the IMU is configured after the run directory exists."""
        problem = rate_problem(self.protocol, self.rate_hz)
        if problem:
            raise PydanticCustomError(
                "rate", "rate_hz = {rate}: {problem} for imu.protocol '{protocol}'",
                {"rate": self.rate_hz, "problem": problem, "protocol": self.protocol})
        return self


class Table(Section):
    """The two-axis turntable and its limits."""

    protocol: Literal["scpi-table", "cia402"] = key("scpi-table", "turntable protocol")
    port: str = key("socket://192.0.2.10:9888", "socket://host:port, serial or can://")
    max_rate_deg_s: float = key(30.0, "axis rate limit", "deg/s", ge=MIN_RATE_DEG_S,
                                le=MAX_RATE_DEG_S)
    max_accel_deg_s2: float = key(30.0, "axis acceleration limit", "deg/s^2",
                                  ge=MIN_ACCEL_DEG_S2, le=MAX_ACCEL_DEG_S2)
    inner_travel_deg: Travel = key([], "inner-axis stops [lo, hi]; [] for none", "deg")
    outer_travel_deg: Travel = key([], "outer-axis stops [lo, hi]; [] for none", "deg")
    timeout_s: float = key(1.0, "reply timeout per command", "s", ge=0.01, le=30.0)
    position_tolerance_deg: float = key(0.01, "in position: |actual - planned| at most "
                                        "this", "deg", ge=1e-6, le=10.0)
    settle_timeout_s: float = key(5.0, "IMU time allowed past a move's planned end to be "
                                  "in position", "s", ge=0.0, le=600.0)
    watchdog_s: float = key(2.0, "a real table stops by itself when the bench falls silent "
                            "this long (killed, crashed, unplugged); 0: off, else at least "
                            f"{MIN_WATCHDOG_S:g}; --sim runs do not arm it", "s", ge=0.0,
                            le=MAX_WATCHDOG_S)

    @model_validator(mode="after")
    def _watchdog_off_or_long_enough(self) -> Table:
        try:
            check_watchdog_s(self.watchdog_s)  # the drivers' rule
        except UsageError as exc:
            raise PydanticCustomError("watchdog", str(exc)) from None
        return self

    def travel(self, axis_name: str) -> tuple[float, float] | None:
        """(lo, hi) of the ``inner`` or ``outer`` axis, or None without stops."""
        t = getattr(self, f"{axis_name}_travel_deg")
        return (float(t[0]), float(t[1])) if t else None


class Nav(Section):
    """The navigation trial."""

    duration_s: float = key(11880.0, "navigation trial length", "s", ge=1.0, le=1.0e6)
    scheme: Literal["improved", "classic"] = key("improved", "16-position scheme")


class Attitude(Section):
    """Attitude of the table's base (b frame) in the navigation frame."""

    heading_deg: float = key(1.0, "base heading", "deg", ge=-360.0, le=360.0)
    pitch_deg: float = key(0.5, "base pitch", "deg", ge=-90.0, le=90.0)
    roll_deg: float = key(0.2, "base roll", "deg", ge=-180.0, le=180.0)


# a scale-factor error triad (x, y, z): at most 1 % each
ScaleFactorPpm = Annotated[list[Annotated[float, Field(ge=-1.0e4, le=1.0e4)]], XYZ]


def _misalignment() -> Any:
    """A misalignment key: arcsec, up to a degree either way, none by default."""
    return key(0.0, "", "arcsec", ge=-3600.0, le=3600.0)


class GyroMisalignment(Components3):
    """Gyro misalignments: ``ij`` couples true axis j into measured axis i."""

    xy: float = _misalignment()
    xz: float = _misalignment()
    yx: float = _misalignment()
    yz: float = _misalignment()
    zx: float = _misalignment()
    zy: float = _misalignment()


class AccelMisalignment(Components3):
    """Accelerometer misalignments (the accelerometer triad defines the r frame)."""

    yx: float = _misalignment()
    zx: float = _misalignment()
    zy: float = _misalignment()


class ImuErrorsSection(Section):
    """The simulated sensor's deterministic errors. Given in a file (or a scenario) the
    section replaces the default errors whole: a key it leaves out is zero. Sizes beyond
    a first-order error model's reach are refused."""

    accel_bias_ug: Annotated[list[Annotated[float, Field(ge=-1.0e5, le=1.0e5)]], XYZ] = key(
        [0.0, 0.0, 0.0], "accelerometer bias (x, y, z), at most 0.1 g", "ug")
    accel_scale_factor_ppm: ScaleFactorPpm = key(
        [0.0, 0.0, 0.0], "accelerometer scale factor error, at most 1 %", "ppm")
    accel_misalignment_arcsec: AccelMisalignment = key(
        AccelMisalignment(), "accelerometer misalignment {yx, zx, zy}, at most 1 deg",
        "arcsec")
    gyro_drift_deg_h: Annotated[list[Annotated[float, Field(ge=-100.0, le=100.0)]], XYZ] = key(
        [0.0, 0.0, 0.0], "gyro drift (x, y, z)", "deg/h")
    gyro_scale_factor_ppm: ScaleFactorPpm = key(
        [0.0, 0.0, 0.0], "gyro scale factor error, at most 1 %", "ppm")
    gyro_misalignment_arcsec: GyroMisalignment = key(
        GyroMisalignment(), "gyro misalignment {xy, xz, yx, yz, zx, zy}, at most 1 deg",
        "arcsec")


# paper Table 2, with Table 4's gyro misalignments (bench.nav.imu_errors)
PAPER_IMU_ERRORS = ImuErrorsSection.model_validate(PAPER_ERRORS.to_dict())


class Noise(Section):
    """The simulated sensor's noise; on simulated hardware also the filters' data sheet."""

    gyro_arw_deg_rt_h: float = key(0.0, "gyro angle random walk", "deg/sqrt(h)", ge=0.0,
                                   le=1.0)
    accel_white_ug_rt_hz: float = key(0.0, "accelerometer white noise (velocity random "
                                      "walk)", "ug/sqrt(Hz)", ge=0.0, le=1.0e4)
    gyro_bias_instability_deg_h: float = key(0.0, "steady-state sigma of the gyro's "
                                             "first-order Gauss-Markov drift", "deg/h",
                                             ge=0.0, le=10.0)
    accel_bias_instability_ug: float = key(0.0, "steady-state sigma of the accelerometer's "
                                           "Gauss-Markov bias", "ug", ge=0.0, le=1.0e4)
    bias_tau_s: float = key(300.0, "correlation time of both Gauss-Markov biases", "s",
                            gt=0.0, le=1.0e6)
    gyro_quantum_rad: float = key(0.0, "gyro output quantum, remainder carried (direct "
                                  "transport only; 0: off)", "rad", ge=0.0, le=1.0e-3)
    accel_quantum_mps: float = key(0.0, "accelerometer output quantum (direct transport "
                                   "only; 0: off)", "m/s", ge=0.0, le=1.0)


class SwayAmplitude(Components3):
    """Sway amplitude per axis."""

    roll: float = key(0.0, "", "deg", ge=0.0, le=30.0)
    pitch: float = key(0.0, "", "deg", ge=0.0, le=30.0)
    yaw: float = key(0.0, "", "deg", ge=0.0, le=30.0)


class SwayPeriod(Components3):
    """Sway period per axis."""

    roll: float = key(7.0, "", "s", gt=0.0, le=1000.0)
    pitch: float = key(9.0, "", "s", gt=0.0, le=1000.0)
    yaw: float = key(12.0, "", "s", gt=0.0, le=1000.0)


class Disturbance(Section):
    """Motion of the base: sinusoidal sway, vibration, and the IMU's lever arm."""

    sway_amplitude_deg: SwayAmplitude = key(SwayAmplitude(), "sway amplitude {roll, "
                                            "pitch, yaw}", "deg")
    sway_period_s: SwayPeriod = key(SwayPeriod(), "sway period {roll, pitch, yaw}", "s")
    vibration_rms_mps: float = key(0.0, "3-D rms base velocity of the vibration", "m/s",
                                   ge=0.0, le=1.0)
    vibration_band_hz: Annotated[list[Annotated[float, Field(gt=0.0, le=500.0)]],
                                 LOW_HIGH] = key(
        [2.0, 20.0], "vibration frequencies [low, high], uniform; high at most half "
        "imu.rate_hz", "Hz")
    vibration_components: int = key(8, "seeded sinusoids per axis", ge=1, le=64)
    lever_arm_m: Annotated[list[Annotated[float, Field(ge=-10.0, le=10.0)]], XYZ] = key(
        [0.0, 0.0, 0.0], "sway centre to IMU, b frame (x, y, z)", "m")

    @model_validator(mode="after")
    def _band_ordered(self) -> Disturbance:
        lo, hi = self.vibration_band_hz
        if lo >= hi:
            raise PydanticCustomError("band", "vibration_band_hz: expected [low, high] Hz "
                                      "with low < high, got {band}",
                                      {"band": list(self.vibration_band_hz)})
        return self


class Faults(Section):
    """Simulated fault drills (a negative time means never)."""

    imu_silence_at_s: float = key(NEVER, "IMU stops sending at this IMU time", "s",
                                  ge=NEVER, le=1.0e7)
    imu_silence_s: float = key(5.0, "how long the IMU stays silent", "s", ge=0.0, le=1.0e7)
    imu_corrupt_rate: float = key(0.0, "probability of flipping each byte", ge=0.0, le=0.5)
    imu_invalid_rate: float = key(0.0, "probability that a sample's own status marks its "
                                  "gyros invalid", ge=0.0, le=0.99)
    imu_nan_rate: float = key(0.0, "probability that a sample's gyro x is NaN (kvh1750)",
                              ge=0.0, le=0.99)
    imu_duplicate_rate: float = key(0.0, "probability that a sample is sent twice", ge=0.0,
                                    le=0.99)
    table_no_reply_at_s: float = key(NEVER, "table stops replying at this IMU time", "s",
                                     ge=NEVER, le=1.0e7)
    interlock_trip_at_s: float = key(NEVER, "interlock opens at this IMU time", "s",
                                     ge=NEVER, le=1.0e7)
    interlock_trip_axis: int = key(1, "axis whose interlock trips (1 inner, 2 outer)",
                                   ge=1, le=2)

    def armed(self) -> list[str]:
        """The drills that fire: a time set (>= 0) or a rate above 0 (not their
        parameters, imu_silence_s and interlock_trip_axis)."""
        times = ("imu_silence_at_s", "table_no_reply_at_s", "interlock_trip_at_s")
        rates = ("imu_corrupt_rate", "imu_invalid_rate", "imu_nan_rate", "imu_duplicate_rate")
        return [k for k in times if getattr(self, k) >= 0] + \
            [k for k in rates if getattr(self, k) > 0]


SCENARIOS = ("paper", "realistic", "disturbed", "lab")
RESULT_ONLY_READ_S = 20.0  # IMU seconds a direct read spans at least in a result-only run


MIN_SPEED = 0.01  # the slowest simulated pace, as a multiple of real time


def speed_problem(speed: float) -> str | None:
    """What is wrong with a simulated pace (a multiple of real time; 0: as fast as the
    host allows), or None: below MIN_SPEED a run would never end (1e-9: an 11 s check in
    350 years). The one statement of the rule, for sim.speed and bench sim serve."""
    if 0.0 < speed < MIN_SPEED:
        return (f"expected 0 (as fast as the host allows) or at least {MIN_SPEED:g} "
                f"({1 / MIN_SPEED:g} times slower than real time)")
    return None


class Sim(Section):
    """Simulated hardware. ``noise`` and ``disturbance`` come from the scenario; on
    real hardware they are absent unless given."""

    scenario: Literal["paper", "realistic", "disturbed", "lab"] = key(
        "paper", "scenario supplying the defaults of [site], [imu], [nav] and [sim.*] "
        "(bench/settings/scenarios)")
    seed: int = key(1, "seed of the one random generator", ge=0, le=2**63 - 1)
    transport: Literal["wire", "direct"] = key("wire", "emulators on a wire, or in-process")
    imu_link: Literal["tcp", "pty"] = key(
        "tcp", "the wire of a simulated serial IMU (kvh1750, stim300): loopback TCP, as "
        "through a serial device server, or a pty, as through a tty")
    speed: float = key(0.0, "pace as a multiple of real time; 0: as fast as read", ge=0.0,
                       le=1000.0)
    batch_samples: int = key(200, "samples per read (direct transport); a read also ends at "
                             "the next event of the path; a campaign case that keeps no "
                             f"run directory reads at least {RESULT_ONLY_READ_S:g} s at a "
                             "time", ge=1, le=10000)
    quadrature_nodes: int = key(3, "Gauss-Legendre nodes per sub-interval of a sample "
                                "(3 is exact for gimbal and sway motion; vibration wants 4)",
                                ge=2, le=8)
    attitude: Attitude = key(Attitude(), "base attitude")
    imu_errors: ImuErrorsSection = key(PAPER_IMU_ERRORS, "sensor errors (default: paper "
                                       "Table 2 and Table 4)")
    noise: Noise | None = key(None, "sensor noise")
    disturbance: Disturbance | None = key(None, "base motion")
    faults: Faults = key(Faults(), "fault drills (wire transport only)")

    @model_validator(mode="after")
    def _speed_off_or_watchable(self) -> Sim:
        problem = speed_problem(self.speed)
        if problem is not None:
            raise PydanticCustomError("speed", "speed = {value}: {problem}",
                                      {"value": f"{self.speed:g}", "problem": problem})
        return self

    @model_validator(mode="after")
    def _drills_on_the_wire(self) -> Sim:
        """The direct transport has no fault injection: an armed drill would be ignored."""
        armed = self.faults.armed()
        if armed and self.transport == "direct":
            raise PydanticCustomError(
                "drills", "faults.{key} = {value}: fault drills run on the wire emulators; "
                "the direct transport has no fault injection: expected sim.transport = "
                "\"wire\"", {"key": armed[0], "value": getattr(self.faults, armed[0])})
        return self
