"""``bench export RUN_DIR --format psins|csv``: a recorded run's IMU increments and table
angles for other tools.

The IMU data is decoded from ``raw/`` by the same decoder as the live run. ``psins``
writes ``imu.mat`` (scipy.io.savemat) in the layout PSINS users load: ``imu = [wx wy wz fx
fy fz t]``, angle increments in rad and velocity increments in m/s over each sample
interval, t in s, the axes turned to PSINS's right-front-up body frame; ``table`` holds
each recorded table status ``[t axis position_deg rate_deg_s]``. ``csv`` writes
``imu.csv`` and ``table.csv`` in the bench's own r frame (x forward, y up, z right).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path as FsPath
from typing import TYPE_CHECKING

from bench.commands.arg_types import path_name

if TYPE_CHECKING:
    import numpy as np

    from bench.recording import Recording

NUM = r"[-0-9.eE+]+"
# a status reply as the direct table logs it, and the scpi-table's position/rate queries
STATUS = re.compile(rf"^(?P<t>{NUM}) status (?P<axis>\d+) -> AxisStatus\("
                    rf"position_deg=(?P<pos>{NUM}), rate_deg_s=(?P<rate>{NUM})")
READ = re.compile(rf"^(?P<t>{NUM}) :read:(?P<what>position|rate)\? (?P<axis>\d+) -> "
                  rf"(?P<value>{NUM})\s*$")
# any exchange as the recorder writes it: IMU time, the command, " -> ", the reply
LINE = re.compile(rf"^(?P<t>{NUM}) .* ->( |$)")
# r frame (x forward, y up, z right) -> PSINS body frame (x right, y forward, z up)
R_TO_RFU = (2, 0, 1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a run's IMU increments and table angles",
                       description="Write a recorded run's IMU increments and table angles "
                                   "as a PSINS-style .mat file or as CSV. The recording "
                                   "is checked as `bench replay` checks it: exit 2 when "
                                   "RUN_DIR is not a readable recording, 4 when its IMU "
                                   "data is shorter or more damaged than the run's result "
                                   "says (nothing is written).")
    p.add_argument("dir", metavar="RUN_DIR", help="output directory of a `bench run`")
    p.add_argument("--format", choices=("psins", "csv"), required=True)
    p.add_argument("--out", metavar="DIR", type=path_name,
                   help="where to write: a new or empty directory (default RUN_DIR/export)")
    p.set_defaults(func=handle)


def read_imu(rec: Recording) -> tuple[np.ndarray, float]:
    """(n, 7) array [dtheta_x, dtheta_y, dtheta_z, dv_x, dv_y, dv_z, t] in the r frame,
    and the rate in Hz, from the run's raw/ recording; RecordingShort (exit 4) when it
    holds less than the run read, in the words of `bench replay` (nothing is exported
    that would pass for the run)."""
    import numpy as np

    from bench.recording import RecordingShort, shortfall
    from bench.result import imu_group

    parts = []
    end_s = 0.0
    imu = rec.imu()
    with imu:
        for batch in imu.batches(timeout_s=0.5):
            parts.append(np.column_stack([batch.dtheta_rad, batch.dv_mps, batch.time_s]))
            end_s = float(batch.time_s[-1])
        rate_hz = float(imu.rate_hz)
    data = np.concatenate(parts) if parts else np.zeros((0, 7))
    now = imu_group(rate_hz, len(data), imu.health)
    duration_s = rec.module.build_path(rec.cfg).duration_s
    short = shortfall(rec.original, now, imu.health.resyncs, end_s, duration_s, rec.data)
    if short is not None:
        raise RecordingShort(f"{short}; nothing exported")
    return data, rate_hz


def read_table_log(rec: Recording) -> np.ndarray:
    """(m, 4) array [t, axis, position_deg, rate_deg_s] of the recorded status replies;
    ConfigError (exit 2) naming raw/table.log and its line when it is missing, not
    text, or holds a line that is not an exchange as the recorder writes it (a last
    line cut short is left out only for a run killed before its result)."""
    import numpy as np

    from bench.errors import ConfigError

    log = rec.run_dir / "raw" / "table.log"
    expected = "expected the turntable log the recorder writes (IMU time, command -> reply)"
    try:
        text = log.read_bytes().decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{log}: missing; {expected}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{log}: not text (byte {exc.start} is not UTF-8); "
                          f"{expected}") from None
    lines = text.split("\n")
    killed = rec.original.get("status") in (None, "running")
    if lines[-1] and killed:
        lines.pop()  # the line a kill cut short
    rows: list[list[float]] = []
    for n, line in enumerate(lines, 1):
        if not line and n == len(lines):
            break
        try:
            _parse_line(line, rows)
        except ValueError:
            cut = " (cut short)" if n == len(lines) else ""
            raise ConfigError(f"{log}: line {n} garbled{cut}: {line[:60]!r}; "
                              f"{expected}") from None
    return np.asarray(rows, dtype=float).reshape(-1, 4)


def _parse_line(line: str, rows: list[list[float]]) -> None:
    """Add a status reply of one table.log line to ``rows``; ValueError if the line is
    not an exchange."""
    m = LINE.match(line)
    if m is None:
        raise ValueError(line)
    float(m["t"])
    m = STATUS.match(line)
    if m:
        rows.append([float(m["t"]), float(m["axis"]), float(m["pos"]), float(m["rate"])])
        return
    m = READ.match(line)
    if m is None:
        return
    t, axis, value = float(m["t"]), float(m["axis"]), float(m["value"])
    if m["what"] == "position":
        rows.append([t, axis, value, float("nan")])
    elif rows and rows[-1][0] == t and rows[-1][1] == axis:
        rows[-1][3] = value  # the rate read right after that position


def export(run_dir: FsPath, fmt: str, out: FsPath) -> list[FsPath]:
    """Write the export files into ``out``, a new or empty directory (else ConfigError,
    exit 2, as for a run: an export never overwrites another); return their paths. The
    recording is checked as `bench replay` checks it (bench/recording.py)."""
    from bench.errors import ConfigError
    from bench.recording import open_recording, require_imu_data
    from bench.run_record import check_out_dir

    check_out_dir(out, why="an export never overwrites another")
    if not (run_dir / "raw").is_dir():
        raise ConfigError(f"{run_dir} is not a recorded run: expected raw/ in it")
    require_imu_data(run_dir)
    rec = open_recording(run_dir)
    table = read_table_log(rec)
    data, rate_hz = read_imu(rec)
    try:
        return _write(data, rate_hz, table, fmt, out)
    except OSError as exc:  # the disk full, or the directory gone meanwhile
        raise ConfigError(f"--out {out}: cannot write there ({exc.strerror or exc}); "
                          f"expected a writable directory") from None


def _write(data, rate_hz: float, table, fmt: str, out: FsPath) -> list[FsPath]:
    import numpy as np

    out.mkdir(parents=True, exist_ok=True)
    if fmt == "psins":
        from scipy.io import savemat

        imu = np.column_stack([data[:, list(R_TO_RFU)], data[:, [3 + i for i in R_TO_RFU]],
                               data[:, 6]])
        path = out / "imu.mat"
        savemat(path, {"imu": imu, "table": table, "ts": 1.0 / rate_hz,
                       "frame": "right-front-up (PSINS b frame): x right, y forward, z up",
                       "units": "rad, m/s per sample interval; t in s; table angles deg"})
        return [path]
    imu_csv, table_csv = out / "imu.csv", out / "table.csv"
    np.savetxt(imu_csv, data, delimiter=",", fmt="%.17g", comments="",
               header="dtheta_x_rad,dtheta_y_rad,dtheta_z_rad,dv_x_mps,dv_y_mps,dv_z_mps,"
                      "t_s")
    np.savetxt(table_csv, table, delimiter=",", fmt="%.17g", comments="",
               header="t_s,axis,position_deg,rate_deg_s")
    return [imu_csv, table_csv]


def handle(args: argparse.Namespace) -> int:
    run_dir = FsPath(args.dir)
    out = FsPath(args.out) if args.out is not None else run_dir / "export"
    paths = export(run_dir, args.format, out)
    print(f"bench: exported {', '.join(str(p) for p in paths)}")
    return 0
