"""The object dictionary of one turntable axis drive (CiA 402, profile position mode),
built in code so that the host driver and the simulated drive share one definition.

Units: position 0.0001 deg per count, velocity counts/s, acceleration counts/s^2.
"""

from __future__ import annotations

from canopen import objectdictionary as od
from canopen.objectdictionary import datatypes as dt

COUNTS_PER_DEG = 10_000  # 0.0001 deg per count (wire-protocols.md)

# Objects used (index: name)
DEVICE_TYPE = 0x1000
CONSUMER_HEARTBEAT = 0x1016  # sub 1: producer node-ID << 16 | heartbeat time ms (0: off)
HEARTBEAT_MS = 0x1017
ABORT_CONNECTION_OPTION = 0x6007  # what the drive does when the host's heartbeat stops
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
QUICK_STOP_OPTION = 0x605A
MODES_OF_OPERATION = 0x6060
MODES_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_POSITION = 0x607A
SOFTWARE_POSITION_LIMIT = 0x607D  # sub 1 min, sub 2 max (counts)
MAX_PROFILE_VELOCITY = 0x607F
PROFILE_VELOCITY = 0x6081
PROFILE_ACCELERATION = 0x6083
PROFILE_DECELERATION = 0x6084
MAX_ACCELERATION = 0x60C5
TARGET_VELOCITY = 0x60FF
SUPPORTED_MODES = 0x6502

# 0x6007 values (CiA 402): no action, fault signal, disable voltage, quick stop
(ON_LOSS_NOTHING, ON_LOSS_FAULT, ON_LOSS_DISABLE_VOLTAGE, ON_LOSS_QUICK_STOP) = range(4)

MODE_PROFILE_POSITION = 1
MODE_PROFILE_VELOCITY = 3

# Controlword bits beyond the state-machine commands (CiA 402 profile position mode)
CW_NEW_SETPOINT = 1 << 4
CW_CHANGE_IMMEDIATELY = 1 << 5
CW_RELATIVE = 1 << 6
CW_FAULT_RESET = 1 << 7
CW_HALT = 1 << 8

# Statusword bits
SW_FAULT = 1 << 3
SW_TARGET_REACHED = 1 << 10
SW_SETPOINT_ACK = 1 << 12
SW_STOPPED_NOT_AT_TARGET = 1 << 14  # manufacturer-specific (ours): halted, not at target

# SDO abort codes the drive uses for refusals (docs/table-protocols.md)
ABORT_VALUE_RANGE = 0x06090030   # beyond a limit (scpi ERR 4)
ABORT_DEVICE_STATE = 0x08000022  # not OPERATION ENABLED / wrong mode (scpi ERR 3)
ABORT_FAULT_LATCHED = 0x08000020  # fault latched (scpi ERR 5)

DEVICE_TYPE_402 = 0x00020192  # CiA 402 drive, servo


def _var(index: int, name: str, data_type: int, access: str = "rw", default: int = 0,
         subindex: int = 0) -> od.ODVariable:
    var = od.ODVariable(name, index, subindex)
    var.data_type = data_type
    var.access_type = access
    var.default = default
    return var


def make_object_dictionary(node_id: int, max_rate_deg_s: float = 100.0,
                           max_accel_deg_s2: float = 100.0) -> od.ObjectDictionary:
    """The dictionary of the axis drive at ``node_id``."""
    d = od.ObjectDictionary()
    d.node_id = node_id
    max_v = int(round(max_rate_deg_s * COUNTS_PER_DEG))
    max_a = int(round(max_accel_deg_s2 * COUNTS_PER_DEG))
    for var in (
        _var(DEVICE_TYPE, "Device type", dt.UNSIGNED32, "ro", DEVICE_TYPE_402),
        _var(HEARTBEAT_MS, "Producer heartbeat time", dt.UNSIGNED16, "rw", 0),
        _var(ABORT_CONNECTION_OPTION, "Abort connection option code", dt.INTEGER16, "rw",
             ON_LOSS_FAULT),
        _var(ERROR_CODE, "Error code", dt.UNSIGNED16, "ro"),
        _var(CONTROLWORD, "Controlword", dt.UNSIGNED16, "rw"),
        _var(STATUSWORD, "Statusword", dt.UNSIGNED16, "ro"),
        _var(QUICK_STOP_OPTION, "Quick stop option code", dt.INTEGER16, "rw", 0),
        _var(MODES_OF_OPERATION, "Modes of operation", dt.INTEGER8, "rw"),
        _var(MODES_DISPLAY, "Modes of operation display", dt.INTEGER8, "ro"),
        _var(POSITION_ACTUAL, "Position actual value", dt.INTEGER32, "ro"),
        _var(VELOCITY_ACTUAL, "Velocity actual value", dt.INTEGER32, "ro"),
        _var(TARGET_POSITION, "Target position", dt.INTEGER32, "rw"),
        _var(MAX_PROFILE_VELOCITY, "Max profile velocity", dt.UNSIGNED32, "ro", max_v),
        _var(PROFILE_VELOCITY, "Profile velocity", dt.UNSIGNED32, "rw"),
        _var(PROFILE_ACCELERATION, "Profile acceleration", dt.UNSIGNED32, "rw"),
        _var(PROFILE_DECELERATION, "Profile deceleration", dt.UNSIGNED32, "rw"),
        _var(MAX_ACCELERATION, "Max acceleration", dt.UNSIGNED32, "ro", max_a),
        _var(TARGET_VELOCITY, "Target velocity", dt.INTEGER32, "rw"),
        _var(SUPPORTED_MODES, "Supported drive modes", dt.UNSIGNED32, "ro",
             (1 << (MODE_PROFILE_POSITION - 1)) | (1 << (MODE_PROFILE_VELOCITY - 1))),
    ):
        d.add_object(var)
    rec = od.ODRecord("Software position limit", SOFTWARE_POSITION_LIMIT)
    rec.add_member(_var(SOFTWARE_POSITION_LIMIT, "Highest sub-index", dt.UNSIGNED8, "ro", 2,
                        subindex=0))
    rec.add_member(_var(SOFTWARE_POSITION_LIMIT, "Min position limit", dt.INTEGER32, "rw",
                        -(2**31), subindex=1))
    rec.add_member(_var(SOFTWARE_POSITION_LIMIT, "Max position limit", dt.INTEGER32, "rw",
                        2**31 - 1, subindex=2))
    d.add_object(rec)
    hb = od.ODArray("Consumer heartbeat time", CONSUMER_HEARTBEAT)
    hb.add_member(_var(CONSUMER_HEARTBEAT, "Highest sub-index", dt.UNSIGNED8, "ro", 1,
                       subindex=0))
    hb.add_member(_var(CONSUMER_HEARTBEAT, "Consumer heartbeat time", dt.UNSIGNED32, "rw", 0,
                       subindex=1))
    d.add_object(hb)
    return d


def states(statusword: int, mode_code: int) -> tuple[str, str, str]:
    """(state, interlock, mode) as AxisStatus names them, from a drive's statusword and
    its modes of operation display (docs/table-protocols.md, status mapping)."""
    enabled = (statusword & 0x6F) == 0x27  # OPERATION ENABLED
    if statusword & SW_FAULT:
        state, interlock = "Fault", "Fault"
    else:
        interlock = "Closed" if enabled else "Open"
        if not statusword & SW_TARGET_REACHED:
            state = "Moving"
        elif statusword & SW_STOPPED_NOT_AT_TARGET:
            state = "Stopped"
        else:
            state = "InPosition"
    mode = "Off"
    if enabled:
        mode = {MODE_PROFILE_POSITION: "Position",
                MODE_PROFILE_VELOCITY: "Rate"}.get(mode_code, "Off")
    return state, interlock, mode


def deg_to_counts(deg: float) -> int:
    return int(round(deg * COUNTS_PER_DEG))


def counts_to_deg(counts: int) -> float:
    return counts / COUNTS_PER_DEG
