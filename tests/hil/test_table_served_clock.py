"""`bench sim serve table` runs on honest wall-clock time: a client that commands a
90 deg move at 20 deg/s and 20 deg/s^2 sees the axis follow the trapezoid from the
command on, and InPosition 5.5 s (+-0.1 s) after it.

Every reply is judged against the interval in which the server can have answered it
(between the client's send and its receive), so the bounds hold on a loaded machine:
a reply evaluated at server time tau, for a command that acted at tau_c, has
send - recv_c <= tau - tau_c <= recv - send_c."""

from __future__ import annotations

import socket
import subprocess
import sys
import time

import _forked
import numpy as np

RATE_DEG_S, ACC_DEG_S2, MOVE_DEG = 20.0, 20.0, 90.0
MOVE_S = MOVE_DEG / RATE_DEG_S + RATE_DEG_S / ACC_DEG_S2  # 5.5 s
TOL_S = 0.1


def trapezoid_deg(t_s: float) -> float:
    """Angle of the 90 deg move t_s after its start (closed form, not the bench's code)."""
    t_acc = RATE_DEG_S / ACC_DEG_S2
    t = min(max(t_s, 0.0), MOVE_S)
    if t <= t_acc:
        return 0.5 * ACC_DEG_S2 * t * t
    if t <= MOVE_S - t_acc:
        return 0.5 * ACC_DEG_S2 * t_acc**2 + RATE_DEG_S * (t - t_acc)
    return MOVE_DEG - 0.5 * ACC_DEG_S2 * (MOVE_S - t) ** 2


class Client:
    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("socket://").rsplit(":", 1)
        self._sock = socket.create_connection((host, int(port)), timeout=10)
        self._f = self._sock.makefile("rw", encoding="ascii", newline="\n")

    def query(self, line: str) -> tuple[float, str, float]:
        t_send = time.monotonic()
        self._f.write(line + "\n")
        self._f.flush()
        reply = self._f.readline().strip()
        return t_send, reply, time.monotonic()

    def close(self) -> None:
        self._sock.close()


def test_served_table_moves_on_the_wall_clock():
    p = _forked.Popen([sys.executable, "-m", "bench", "sim", "serve", "table", "--tcp",
                       "127.0.0.1:0"], stdout=subprocess.PIPE, text=True)
    try:
        url = p.stdout.readline().strip()
        c = Client(url)
        assert c.query(f":limit:rate 1,{RATE_DEG_S:g}")[1] == "OK"
        assert c.query(f":limit:acc 1,{ACC_DEG_S2:g}")[1] == "OK"
        send_c, reply, recv_c = c.query(f":demand:position 1,{MOVE_DEG:g}")
        assert reply == "OK"
        first_in_position = None
        checked = 0
        while time.monotonic() - send_c < MOVE_S + 1.0:
            s0, state, r0 = c.query(":read:status? 1")
            s1, pos, r1 = c.query(":read:position? 1")
            lo_s, hi_s = s0 - recv_c, r0 - send_c  # where the status can have been taken
            if state == "Moving":
                assert lo_s < MOVE_S + TOL_S, (lo_s, state)
            else:
                assert state == "InPosition", state
                assert hi_s > MOVE_S - TOL_S, (hi_s, state)
                first_in_position = first_in_position or (lo_s, hi_s)
            deg = float(pos)
            lo_deg = trapezoid_deg(s1 - recv_c - TOL_S)
            hi_deg = trapezoid_deg(r1 - send_c + TOL_S)
            assert lo_deg - 1e-6 <= deg <= hi_deg + 1e-6, (s1 - recv_c, r1 - send_c, deg)
            checked += 1
            time.sleep(0.02)
        c.close()
        assert first_in_position is not None
        assert checked > 20
        assert np.isclose(trapezoid_deg(MOVE_S), MOVE_DEG)
    finally:
        p.terminate()
        p.wait(10)
