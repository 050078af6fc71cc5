"""``bench table``: send turntable commands by hand (status, home, move, rate, stop, ...).

Motion stays inside the bench's table limits: those of ``[table]`` in ``--config`` and
``--set`` (by default 30 deg/s, 30 deg/s^2 and no end stops). A rate beyond the rate
limit or below what the commands carry, a move whose target lies beyond an axis's
travel, or one farther than the axis turns at its rate limit in the longest path
(bench.table_limits), is refused before anything is sent (exit 2); a move goes out at
the rate and acceleration limits. A ``--wait`` that
ends without the axis settled (timeout, fault, Ctrl-C) stops the moved axes first.
Errors are one line (the port, the command and the table's reply) with the exit codes
of cli.md: 2 for bad usage, 4 for a table fault, refusal, interlock or timeout.
"""

from __future__ import annotations

import argparse
import functools
import json
from typing import Any

from bench.commands.arg_types import finite, positive

AXIS_NAMES = {"1": 1, "2": 2, "inner": 1, "outer": 2}


def _axis(text: str) -> int:
    try:
        return AXIS_NAMES[text.lower()]
    except KeyError:
        raise argparse.ArgumentTypeError(
            f"axis '{text}': expected 1, 2, inner or outer") from None


def register(subparsers: argparse._SubParsersAction) -> None:
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--port", required=True,
                        help="table port: socket://HOST:PORT, a serial device or pty path, "
                             "or can://IFACE/CHANNEL")
    common.add_argument("--protocol", choices=("scpi-table", "cia402"), default=None,
                        help="table protocol (default: cia402 for can:// ports, "
                             "else scpi-table)")
    common.add_argument("--timeout", type=positive, default=1.0, metavar="S",
                        help="reply timeout per command, s (default 1)")
    common.add_argument("--wait", type=positive, default=None, metavar="S",
                        help="after a motion command, wait up to S seconds for the axis "
                             "to settle, then print its status (a timeout stops the axis)")
    common.add_argument("--config", metavar="FILE",
                        help="TOML configuration whose [table] limits motion obeys")
    common.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override one config key, e.g. --set table.max_rate_deg_s=20")
    common.add_argument("--json", action="store_true", help="print status as JSON")

    p = subparsers.add_parser("table", help="send turntable commands by hand",
                              description="Send turntable commands by hand. Motion "
                                          "commands enable the axis first (interlock "
                                          "closed, position mode) and stay inside the "
                                          "[table] limits (refused with exit 2 beyond).")
    sub = p.add_subparsers(dest="table_command", metavar="ACTION", required=True)
    sub.add_parser("status", parents=[common], help="position, rate and state of both axes")
    sub.add_parser("idn", parents=[common], help="the table's identity string")
    sub.add_parser("home", parents=[common], help="move both axes to 0 deg")
    for name, what in (("move", "absolute move to DEG"), ("moveby", "relative move by DEG")):
        sp = sub.add_parser(name, parents=[common], help=what)
        sp.add_argument("axis", type=_axis, help="1 (inner), 2 (outer), inner or outer")
        sp.add_argument("deg", type=finite, help="angle, deg")
    sp = sub.add_parser("rate", parents=[common], help="rate mode at DEG_S")
    sp.add_argument("axis", type=_axis, help="1 (inner), 2 (outer), inner or outer")
    sp.add_argument("deg_s", type=finite, help="rate, deg/s")
    sp = sub.add_parser("stop", parents=[common],
                        help="decelerate to rest at the acceleration limit (both axes "
                             "if AXIS is not given)")
    sp.add_argument("axis", type=_axis, nargs="?", default=None)
    sub.add_parser("estop", parents=[common], help="both axes: immediate stop, interlocks open")
    sp = sub.add_parser("reset", parents=[common], help="clear a latched fault, re-enable")
    sp.add_argument("axis", type=_axis)
    sp = sub.add_parser("watchdog-test", parents=[common],
                        help="check the host watchdog: turn AXIS, fall silent, and see "
                             "the table stop by itself (then its fault is cleared)")
    sp.add_argument("axis", type=_axis, help="1 (inner), 2 (outer), inner or outer")
    sp.add_argument("--rate", type=finite, default=10.0, metavar="DEG_S",
                    help="the rate it turns at meanwhile, deg/s (default 10)")
    sp.add_argument("--watchdog", type=positive, default=None, metavar="S",
                    help="the watchdog time, s (default table.watchdog_s of --config)")
    p.set_defaults(func=run)


def _print_status(table, axes, as_json: bool) -> None:
    from drivers.table.base import HOST_LOST_FAULT, Axis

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
        why = (f"  (0x{HOST_LOST_FAULT:X}: stopped itself when its host fell silent; "
               f"look at it, then 'bench table reset {name}')"
               if r["fault_code"] == HOST_LOST_FAULT else "")
        print(f"axis {a} ({name}): {r['position_deg']:.4f} deg  {r['rate_deg_s']:.4f} deg/s  "
              f"{state}  interlock {r['interlock']}  mode {r['mode']}{why}")


def limits(args: argparse.Namespace) -> dict:
    """Axis -> AxisLimits: the [table] limits of --config/--set, else the defaults."""
    from drivers.table.base import Axis, AxisLimits

    if args.config is None and not args.set:
        return {axis: AxisLimits() for axis in Axis}
    from bench.table_limits import path_limits

    return path_limits(_config(args.config, tuple(args.set)))


@functools.cache
def _config(config: str | None, sets: tuple[str, ...]) -> Any:
    """The resolved config of --config/--set, loaded once per command (the limits, the
    watchdog time and the position tolerance all come from it)."""
    from bench import settings
    from bench.run_record import check_config_file

    check_config_file(config)
    return settings.load_config(config, list(sets), sim=False)


def _watchdog_s(args: argparse.Namespace) -> float:
    """--watchdog, else table.watchdog_s of --config/--set (0 there: refused)."""
    from drivers.errors import UsageError

    value = args.watchdog
    if value is None:
        value = _config(args.config, tuple(args.set)).settings.table.watchdog_s
    if not value:
        raise UsageError("watchdog-test: the watchdog time is 0 (table.watchdog_s); "
                         "expected --watchdog S or a config that arms it")
    return float(value)


def _refuse_beyond(axis: int, target_deg: float, lim) -> None:
    from drivers.errors import UsageError

    if lim.travel_deg is not None:
        lo, hi = lim.travel_deg
        if not lo <= target_deg <= hi:
            name = "inner" if axis == 1 else "outer"
            raise UsageError(f"move of axis {axis} to {target_deg:g} deg: beyond its travel "
                             f"[{lo:g}, {hi:g}] deg (table.{name}_travel_deg); nothing sent")


def _check_demand(axis: int, deg: float, relative: bool, lim) -> None:
    """A move's demand (its target, or its step) within what the axis turns at its rate
    limit in the longest path the bench runs; else exit 2, nothing sent."""
    from bench.table_limits import MAX_PATH_S, max_demand_deg
    from drivers.errors import UsageError

    most = max_demand_deg(lim)
    if not abs(deg) <= most:
        raise UsageError(f"move of axis {axis} {'by' if relative else 'to'} {deg:g} deg: "
                         f"beyond +-{most:g} deg (the axis's turn at its rate limit "
                         f"{lim.max_rate_deg_s:g} deg/s over the longest path the bench "
                         f"runs, {MAX_PATH_S:g} s); nothing sent")


def _check_rate(axis: int, rate_deg_s: float, lim) -> None:
    from bench.table_limits import MIN_RATE_DEG_S
    from drivers.errors import UsageError

    if 0.0 < abs(rate_deg_s) < MIN_RATE_DEG_S:
        raise UsageError(f"rate {rate_deg_s:g} deg/s on axis {axis}: below the least the "
                         f"table's commands carry, {MIN_RATE_DEG_S:g} deg/s (0 stops); "
                         f"nothing sent")
    if abs(rate_deg_s) > lim.max_rate_deg_s:
        raise UsageError(f"rate {rate_deg_s:g} deg/s on axis {axis}: beyond the rate limit "
                         f"+-{lim.max_rate_deg_s:g} deg/s (table.max_rate_deg_s); "
                         f"nothing sent")
    if lim.travel_deg is not None and rate_deg_s != 0.0:
        raise UsageError(f"rate mode on axis {axis}: the axis has end stops "
                         f"{list(lim.travel_deg)} deg; nothing sent")


def _move(table, axis: int, deg: float, relative: bool, lim) -> float:
    """Command the move; its target, deg."""
    from drivers.table.base import Axis

    ax = Axis(axis)
    target = table.status(ax).position_deg + deg if relative else deg
    _check_demand(axis, target, False, lim)
    _refuse_beyond(axis, target, lim)
    table.enable(ax)
    table.set_limits(ax, lim.max_rate_deg_s, lim.max_accel_deg_s2)
    if relative:
        table.move_by(ax, deg)
    else:
        table.move_to(ax, deg)
    return target


def run(args: argparse.Namespace) -> int:
    from drivers.table import open_table
    from drivers.table.base import Axis

    _config.cache_clear()  # this command's files, as they are now
    protocol = args.protocol or ("cia402" if args.port.startswith("can://") else "scpi-table")
    cmd = args.table_command
    lims = limits(args)
    if cmd == "rate":
        _check_rate(args.axis, args.deg_s, lims[Axis(args.axis)])
    elif cmd in ("move", "moveby"):
        _check_demand(args.axis, args.deg, cmd == "moveby", lims[Axis(args.axis)])
        if cmd == "move":
            _refuse_beyond(args.axis, args.deg, lims[Axis(args.axis)])
    elif cmd == "home":
        for a in (1, 2):
            _refuse_beyond(a, 0.0, lims[Axis(a)])
    if cmd == "watchdog-test":
        _check_rate(args.axis, args.rate, lims[Axis(args.axis)])
        from bench.commands.table_watchdog import watchdog_test

        return watchdog_test(args, protocol, _watchdog_s(args))
    moved: list[int] = []
    targets: dict[int, float] = {}  # axis -> target deg of a move
    with open_table(protocol, args.port, timeout_s=args.timeout) as table:
        if cmd == "idn":
            print(table.idn())  # UsageError (exit 2) where the protocol has none
            return 0
        if cmd == "home":
            for a in (1, 2):
                moved.append(a)
                targets[a] = _move(table, a, 0.0, False, lims[Axis(a)])
        elif cmd in ("move", "moveby"):
            moved = [args.axis]
            targets[args.axis] = _move(table, args.axis, args.deg, cmd == "moveby",
                                       lims[Axis(args.axis)])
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
            if args.wait is not None and moved and cmd not in ("rate", "stop"):
                _wait(table, moved, args.wait, targets, _tolerance_deg(args))
            _print_status(table, axes, args.json)
        else:
            print("OK")
    return 0


def _tolerance_deg(args: argparse.Namespace) -> float:
    """table.position_tolerance_deg of --config/--set, else its default."""
    return float(_config(args.config, tuple(args.set)).settings.table.position_tolerance_deg)


def _wait(table, moved: list[int], wait_s: float, targets: dict[int, float] | None = None,
          tolerance_deg: float = 0.01) -> None:
    """Wait for the moved axes to settle, then hold each at its target within
    ``tolerance_deg`` (as the runner does: a table that says "in position" elsewhere is
    a fault, exit 4); on any way out but that (a timeout, a fault, a position off its
    target, Ctrl-C/SIGTERM), stop every moved axis first, then raise."""
    from drivers.errors import TableError
    from drivers.table.base import Axis

    try:
        for a in moved:
            table.wait_settled(Axis(a), wait_s)
        for a, target in (targets or {}).items():
            at = table.status(Axis(a)).position_deg
            if not abs(at - target) <= tolerance_deg:
                raise TableError(f"table axis {a}: settled at {at:.4f} deg, {at - target:+.4f} "
                                 f"deg from its target {target:.4f} deg; expected within "
                                 f"{tolerance_deg:g} deg (table.position_tolerance_deg)")
    except BaseException:
        stop_axes(table, moved)
        raise


def stop_axes(table, axes: list[int]) -> None:
    """Stop each axis, signals deferred meanwhile; one that fails to stop is passed (the
    error that brought the caller here is the one to tell)."""
    from bench.signals import PROCESS
    from drivers.table.base import Axis

    with PROCESS.deferred():
        for a in axes:
            try:
                table.stop(Axis(a))
            except Exception:  # noqa: BLE001 - stop the other axis regardless
                pass
