"""``bench table watchdog-test``: commissioning the table's host watchdog by hand.

The bench turns one axis with the watchdog armed, then falls silent as a dead host
would, and watches over a second connection until the table has stopped by itself: the
fault 0x8130 latched, the axis at rest. It then clears that fault on every axis that
latched it, so the table is ready again. If the table does not stop within the watchdog
time plus its ramp and a margin, the bench stops the axis itself and exits 4: that
table is not protected.
"""

from __future__ import annotations

import argparse
import json
import time

from bench.commands.table import stop_axes

MARGIN_S = 2.0  # beyond the watchdog time and the ramp, before the test fails
POLL_S = 0.02


def watchdog_test(args: argparse.Namespace, protocol: str, watchdog_s: float) -> int:
    """Run the test on ``args.axis`` at ``args.rate``; exit code 0 (stopped by itself)
    or 4 (did not: stopped from here)."""
    from drivers.errors import TableError
    from drivers.table import open_table
    from drivers.table.base import HOST_LOST_FAULT, Axis

    axis = Axis(args.axis)
    with open_table(protocol, args.port, timeout_s=args.timeout) as observer:
        accel_deg_s2 = observer.limits(axis).max_accel_deg_s2
        ramp_s = abs(args.rate) / accel_deg_s2
        fault_s = rest_s = None
        try:
            with open_table(protocol, args.port, timeout_s=args.timeout,
                            watchdog_s=watchdog_s) as host:
                host.enable(axis)
                host.set_rate(axis, args.rate)
                time.sleep(ramp_s + 0.2)  # at its rate, fed by the watchdog's keepalive
                host.fall_silent()
                t0 = time.monotonic()
                deadline = t0 + watchdog_s + ramp_s + MARGIN_S
                while rest_s is None and time.monotonic() < deadline:
                    st = observer.status(axis)
                    now = time.monotonic() - t0
                    if fault_s is None and st.fault_code == HOST_LOST_FAULT:
                        fault_s = now
                    if fault_s is not None and st.rate_deg_s == 0.0:
                        rest_s = now
                    time.sleep(POLL_S)
        finally:
            if rest_s is None:  # not stopped by itself (or Ctrl-C, or an error): from here
                stop_axes(observer, [int(axis)])
        passed = rest_s is not None
        cleared = []
        if passed:  # the table is ready again: every axis the watchdog stopped
            for a in Axis:
                if observer.status(a).fault_code == HOST_LOST_FAULT:
                    observer.reset_fault(a)
                    cleared.append(int(a))
    report = {"passed": passed, "axis": int(axis), "watchdog_s": watchdog_s,
              "rate_deg_s": args.rate, "ramp_s": round(ramp_s, 3),
              "fault_s": None if fault_s is None else round(fault_s, 3),
              "at_rest_s": None if rest_s is None else round(rest_s, 3),
              "faults_cleared_on_axes": cleared}
    if args.json:
        print(json.dumps(report))
    elif passed:
        print(f"host watchdog OK: axis {int(axis)} latched 0x{HOST_LOST_FAULT:X} "
              f"{fault_s:.2f} s after the bench stopped feeding it and was at rest "
              f"{rest_s:.2f} s after (watchdog {watchdog_s:g} s, counted from the last "
              f"line or heartbeat; a ramp of {ramp_s:.2f} s from {args.rate:g} deg/s); "
              f"fault cleared on axis {', '.join(map(str, cleared))}")
    if not passed:
        seen = "no fault" if fault_s is None else f"the fault at {fault_s:.2f} s"
        raise TableError(f"host watchdog FAILED on '{args.port}': axis {int(axis)} not at "
                         f"rest {watchdog_s + ramp_s + MARGIN_S:.1f} s after the bench "
                         f"fell silent ({seen}; watchdog {watchdog_s:g} s): this table "
                         "does not stop by itself; stopped it from here")
    return 0

