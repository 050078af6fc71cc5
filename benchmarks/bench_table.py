"""Round-trip latency of one turntable status read, per protocol, against the simulated
tables: scpi-table over loopback TCP (5 queries) and cia402 over the python-can virtual
bus (4 SDO uploads). Prints JSON with medians, in ms."""

from __future__ import annotations

import json

from _common import median_s

from drivers.sim.table_cia402 import Cia402TableServer
from drivers.sim.table_scpi import ScpiTableServer
from drivers.sim.world import World
from drivers.table.base import Axis
from drivers.table.cia402 import Cia402Table
from drivers.table.scpi import ScpiTable


def _median_ms(fn, n: int) -> float:
    return 1e3 * median_s(fn, n)


def main(n: int = 300) -> dict:
    out = {}
    world = World()
    with ScpiTableServer(world) as server, ScpiTable(server.url) as table:
        out["scpi_status_ms"] = _median_ms(lambda: table.status(Axis.INNER), n)
        out["scpi_query_ms"] = _median_ms(lambda: table.query(":read:position? 1"), n)
    world = World()
    with Cia402TableServer(world, "can://virtual/bench-latency"), \
            Cia402Table("can://virtual/bench-latency") as table:
        table.enable(Axis.INNER)
        out["cia402_status_ms"] = _median_ms(lambda: table.status(Axis.INNER), n)
        out["cia402_sdo_read_ms"] = _median_ms(lambda: table._read(Axis.INNER, 0x6064), n)
    out["samples"] = n
    return out


if __name__ == "__main__":
    print(json.dumps(main()))
