"""``bench table``: send turntable commands by hand (status, home, move, rate, stop, ...).

Errors are one line (the port, the command and the table's reply) with the exit codes
of cli.md: 2 for bad usage, 4 for a table fault, refusal, interlock or timeout.
"""

from __future__ import annotations

import argparse
import json

AXIS_NAMES = {"1": 1, "2": 2, "inner": 1, "outer": 2}


def _axis(text: str) -> int:
    try:
        return AXIS_NAMES[text.lower()]
    except KeyError:
        raise argparse.ArgumentTypeError(
            f"axis '{text}': expected 1, 2, inner or outer") from None


def _deg(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}' is not a number") from None
    if value != value or abs(value) == float("inf"):
        raise argparse.ArgumentTypeError(f"'{text}' is not a finite number")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--port", required=True,
                        help="table port: socket://HOST:PORT, a serial device or pty path, "
                             "or can://IFACE/CHANNEL")
    common.add_argument("--protocol", choices=("scpi-table", "cia402"), default=None,
                        help="table protocol (default: cia402 for can:// ports, "
                             "else scpi-table)")
    common.add_argument("--timeout", type=float, default=1.0, metavar="S",
                        help="reply timeout per command, s (default 1)")
    common.add_argument("--wait", type=float, default=None, metavar="S",
                        help="after a motion command, wait up to S seconds for the axis "
                             "to settle, then print its status")
    common.add_argument("--json", action="store_true", help="print status as JSON")

    p = subparsers.add_parser("table", help="send turntable commands by hand",
                              description="Send turntable commands by hand. Motion "
                                          "commands enable the axis first (interlock "
                                          "closed, position mode).")
    sub = p.add_subparsers(dest="table_command", metavar="ACTION", required=True)
    sub.add_parser("status", parents=[common], help="position, rate and state of both axes")
    sub.add_parser("idn", parents=[common], help="the table's identity string")
    sub.add_parser("home", parents=[common], help="move both axes to 0 deg")
    for name, what in (("move", "absolute move to DEG"), ("moveby", "relative move by DEG")):
        sp = sub.add_parser(name, parents=[common], help=what)
        sp.add_argument("axis", type=_axis, help="1 (inner), 2 (outer), inner or outer")
        sp.add_argument("deg", type=_deg, help="angle, deg")
    sp = sub.add_parser("rate", parents=[common], help="rate mode at DEG_S")
    sp.add_argument("axis", type=_axis, help="1 (inner), 2 (outer), inner or outer")
    sp.add_argument("deg_s", type=_deg, help="rate, deg/s")
    sp = sub.add_parser("stop", parents=[common],
                        help="decelerate to rest at the acceleration limit (both axes "
                             "if AXIS is not given)")
    sp.add_argument("axis", type=_axis, nargs="?", default=None)
    sub.add_parser("estop", parents=[common], help="both axes: immediate stop, interlocks open")
    sp = sub.add_parser("reset", parents=[common], help="clear a latched fault, re-enable")
    sp.add_argument("axis", type=_axis)
    p.set_defaults(func=run)


def _print_status(table, axes, as_json: bool) -> None:
    from drivers.table.base import Axis

    rows = {}
    for a in axes:
        st = table.status(Axis(a))
        rows[str(a)] = {"position_deg": st.position_deg, "rate_deg_s": st.rate_deg_s,
                        "state": st.state, "fault_code": st.fault_code,
                        "interlock": st.interlock, "mode": st.mode}
    if as_json:
        print(json.dumps({"axes": rows}))
        return
    for a, r in rows.items():
        name = "inner" if a == "1" else "outer"
        state = f"Fault:{r['fault_code']}" if r["state"] == "Fault" else r["state"]
        print(f"axis {a} ({name}): {r['position_deg']:.4f} deg  {r['rate_deg_s']:.4f} deg/s  "
              f"{state}  interlock {r['interlock']}  mode {r['mode']}")


def run(args: argparse.Namespace) -> int:
    from drivers.errors import UsageError
    from drivers.table import open_table
    from drivers.table.base import Axis

    if not args.timeout > 0:
        raise UsageError(f"--timeout {args.timeout}: expected a positive number of seconds")
    protocol = args.protocol or ("cia402" if args.port.startswith("can://") else "scpi-table")
    cmd = args.table_command
    moved: list[int] = []
    with open_table(protocol, args.port, timeout_s=args.timeout) as table:
        if cmd == "idn":
            print(table.idn())  # UsageError (exit 2) where the protocol has none
            return 0
        if cmd == "home":
            for a in (1, 2):
                table.enable(Axis(a))
                table.move_to(Axis(a), 0.0)
            moved = [1, 2]
        elif cmd in ("move", "moveby"):
            table.enable(Axis(args.axis))
            if cmd == "move":
                table.move_to(Axis(args.axis), args.deg)
            else:
                table.move_by(Axis(args.axis), args.deg)
            moved = [args.axis]
        elif cmd == "rate":
            table.enable(Axis(args.axis))
            table.set_rate(Axis(args.axis), args.deg_s)
            moved = [args.axis]
        elif cmd == "stop":
            moved = [args.axis] if args.axis else [1, 2]
            for a in moved:
                table.stop(Axis(a))
        elif cmd == "estop":
            table.estop()
        elif cmd == "reset":
            table.reset_fault(Axis(args.axis))
            table.enable(Axis(args.axis))
        if cmd == "status" or args.wait is not None:
            axes = moved or [1, 2]
            if args.wait is not None and moved and cmd != "rate":
                try:
                    for a in moved:
                        table.wait_settled(Axis(a), args.wait)
                except KeyboardInterrupt:
                    for a in moved:
                        table.stop(Axis(a))
                    raise
            _print_status(table, axes, args.json)
        else:
            print("OK")
    return 0
