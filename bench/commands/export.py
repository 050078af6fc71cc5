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

from bench.commands.arg_types import path_name

NUM = r"[-0-9.eE+]+"
# a status reply as the direct table logs it, and the scpi-table's position/rate queries
STATUS = re.compile(rf"^(?P<t>{NUM}) status (?P<axis>\d+) -> AxisStatus\("
                    rf"position_deg=(?P<pos>{NUM}), rate_deg_s=(?P<rate>{NUM})")
READ = re.compile(rf"^(?P<t>{NUM}) :read:(?P<what>position|rate)\? (?P<axis>\d+) -> "
                  rf"(?P<value>{NUM})\s*$")
# r frame (x forward, y up, z right) -> PSINS body frame (x right, y forward, z up)
R_TO_RFU = (2, 0, 1)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export", help="export a run's IMU increments and table angles",
                       description="Write a recorded run's IMU increments and table angles "
                                   "as a PSINS-style .mat file or as CSV.")
    p.add_argument("dir", metavar="RUN_DIR", help="output directory of a `bench run`")
    p.add_argument("--format", choices=("psins", "csv"), required=True)
    p.add_argument("--out", metavar="DIR", type=path_name,
                   help="where to write: a new or empty directory (default RUN_DIR/export)")
    p.set_defaults(func=handle)


def read_imu(run_dir: FsPath):
    """(n, 7) array [dtheta_x, dtheta_y, dtheta_z, dv_x, dv_y, dv_z, t] in the r frame,
    and the rate in Hz, from the run's raw/ recording."""
    import numpy as np

    from bench.errors import ConfigError
    from bench.replay import require_imu_data
    from drivers.imu.replay import ReplayImu

    raw = run_dir / "raw"
    if not raw.is_dir():
        raise ConfigError(f"{run_dir} is not a recorded run: expected raw/ in it")
    require_imu_data(run_dir)
    parts = []
    imu = ReplayImu(raw)
    with imu:
        for batch in imu.batches(timeout_s=0.5):
            if len(batch):
                parts.append(np.column_stack([batch.dtheta_rad, batch.dv_mps,
                                              batch.time_s]))
        rate_hz = float(imu.rate_hz)
    data = np.concatenate(parts) if parts else np.zeros((0, 7))
    return data, rate_hz


def read_table_log(run_dir: FsPath):
    """(m, 4) array [t, axis, position_deg, rate_deg_s] of the recorded status replies."""
    import numpy as np

    rows: list[list[float]] = []
    log = run_dir / "raw" / "table.log"
    if log.is_file():
        for line in log.read_text().splitlines():
            m = STATUS.match(line)
            if m:
                rows.append([float(m["t"]), float(m["axis"]), float(m["pos"]),
                             float(m["rate"])])
                continue
            m = READ.match(line)
            if m is None:
                continue
            t, axis, value = float(m["t"]), float(m["axis"]), float(m["value"])
            if m["what"] == "position":
                rows.append([t, axis, value, float("nan")])
            elif rows and rows[-1][0] == t and rows[-1][1] == axis:
                rows[-1][3] = value  # the rate read right after that position
    return np.asarray(rows, dtype=float).reshape(-1, 4)


def export(run_dir: FsPath, fmt: str, out: FsPath) -> list[FsPath]:
    """Write the export files into ``out``, a new or empty directory (else ConfigError,
    exit 2, as for a run: an export never overwrites another); return their paths."""
    from bench.errors import ConfigError
    from bench.run_record import check_out_dir

    check_out_dir(out, why="an export never overwrites another")
    data, rate_hz = read_imu(run_dir)
    table = read_table_log(run_dir)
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
