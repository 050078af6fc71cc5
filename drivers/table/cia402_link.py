"""The cia402 driver's SDO side in a lockstep simulation (drivers/sim/lockstep.py): an
SDO client whose wait follows the simulated drive's word (drivers/replies.py), and which
pins each request frame at the host's present (the drives then act on it there, however
far the host has processed before they read it), and the node that uses it."""

from __future__ import annotations

import queue
import struct
from collections.abc import Callable

from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoClient, SdoCommunicationError
from canopen.sdo.constants import RESPONSE_ABORTED

from drivers.replies import SIM_BACKSTOP_S, ReplyWait, SimLink


class LinkedSdoClient(SdoClient):
    """An SDO client whose wait for a response follows a ReplyWait (drivers/replies.py):
    in a lockstep simulation a drive that chose not to answer times out at once and a
    late answer is waited for."""

    def __init__(self, rx_cobid: int, tx_cobid: int, od, link: SimLink) -> None:
        super().__init__(rx_cobid, tx_cobid, od)
        self.link = link
        self._wait = ReplyWait(self.RESPONSE_TIMEOUT, link, "table")
        # to drives that take pins: the slot each request frame acts at (None: the
        # horizon when it goes out); None here: no pins
        self.pinned: Callable[[], int | None] | None = None

    def send_request(self, request) -> None:
        pinned = self.pinned
        if pinned is None:
            super().send_request(request)
            return
        self.link.pin_commands("table", 1, pinned())
        try:
            super().send_request(request)
        except BaseException:
            self.link.unpin_commands("table", 1)
            raise

    def request_response(self, sdo_request):
        self._wait = ReplyWait(self.RESPONSE_TIMEOUT, self.link, "table")
        return super().request_response(sdo_request)

    def read_response(self):
        while True:
            try:
                response = self.responses.get(block=True, timeout=self._wait.slice_s())
            except queue.Empty:
                if self._wait.expired():
                    raise SdoCommunicationError("No SDO response received") from None
                continue
            if response[0] == RESPONSE_ABORTED:
                raise SdoAbortedError(struct.unpack_from("<L", response, 4)[0])
            return response


class LinkedNode402(BaseNode402):
    """BaseNode402 with a LinkedSdoClient and state-change waits left to the SDOs."""

    def __init__(self, node_id: int, od, link: SimLink) -> None:
        self._link = link
        super().__init__(node_id, od)
        self.TIMEOUT_SWITCH_STATE_FINAL = SIM_BACKSTOP_S
        self.TIMEOUT_SWITCH_STATE_SINGLE = SIM_BACKSTOP_S

    def add_sdo(self, rx_cobid: int, tx_cobid: int) -> SdoClient:
        client = LinkedSdoClient(rx_cobid, tx_cobid, self.object_dictionary, self._link)
        self.sdo_channels.append(client)
        if self.has_network():
            self.network.subscribe(client.tx_cobid, client.on_response)
        return client
