"""A chain fed on a thread of its own, for a stream that does not wait for its reader.

A real IMU streams in real time. Fed in the runner's thread, a chain's heavy step (the
reverse and forward filter passes over the stored coarse-alignment data, in one call)
would leave the runner blind for that long: no IMU read, no signal check, no command
and no stop. ``ChainWorker`` feeds the chain, in order, on a worker thread
(its compiled loops release the GIL), so the runner keeps reading and commanding while
it computes. A simulation in lockstep waits for its reader and keeps feeding the chain
directly (bench/runner.py), so its bytes stay the same every run.

The runner sees a ``Chain``: ``feed`` queues the batch (it waits only when the backlog
passes ``max_backlog_s`` of IMU time, and warns once at a third of that); ``live`` and
``c_rn`` answer at once with the state taken after the batches queued before the
previous call, with the IMU time of the last sample in them (``imu_time_s``: the
recording logs the state there); ``result``, ``history`` and ``start_truth`` wait for
the backlog first. An error of the chain is raised, once, by the next call after it.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from typing import Any

import numpy as np

from bench.contracts import Chain, LiveState, Truth, TruthFn
from drivers.imu.base import ImuBatch

log = logging.getLogger("bench.chain_worker")

_SNAPSHOT = object()  # queued by live(): the worker takes the chain's state there
_STOP = object()


class ChainWorker:
    """``chain`` fed on a worker thread; a ``Chain`` itself (module docstring)."""

    def __init__(self, chain: Chain, rate_hz: float, max_backlog_s: float = 30.0) -> None:
        self.chain = chain
        self.needs_truth = chain.needs_truth
        self.bias_instants_s = chain.bias_instants_s
        self._rate_hz = float(rate_hz)
        self._max_backlog = max(int(round(max_backlog_s * self._rate_hz)), 1)
        self._warned = False  # said once that the chain fell a third of that behind
        self._queue: deque[Any] = deque()
        self._backlog = 0  # samples queued and not yet fed
        self._busy = False  # the worker is feeding an item it took off the queue
        self._cond = threading.Condition()
        self._error: BaseException | None = None
        self._raised = False
        self._state: tuple[LiveState, np.ndarray | None] = ({}, None)
        self._fed_t_s: float | None = None  # the worker's: the last sample fed, IMU time
        self._thread = threading.Thread(target=self._work, name="bench-chain", daemon=True)
        self._thread.start()

    # -- the runner's side ----------------------------------------------------------------
    def feed(self, batch: ImuBatch) -> None:
        """Queue ``batch``; wait while the backlog is past its bound."""
        with self._cond:
            self._raise_error()
            while self._backlog >= self._max_backlog and self._error is None:
                self._cond.wait(0.1)
            self._raise_error()
            self._queue.append(batch)
            self._backlog += len(batch)
            self._cond.notify_all()
            if not self._warned and 3 * self._backlog >= self._max_backlog:
                self._warned = True
                log.warning("the processing is %.1f s of IMU data behind the stream (at "
                            "%.0f s the runner waits for it)", self._backlog / self._rate_hz,
                            self._max_backlog / self._rate_hz)

    def live(self) -> LiveState:
        """The chain's state after the batches queued before the previous call; asks
        for the state after those queued so far. Never raises: a chain's error is for
        ``feed`` and ``drain``."""
        with self._cond:
            if not self._queue or self._queue[-1] is not _SNAPSHOT:
                self._queue.append(_SNAPSHOT)
                self._cond.notify_all()
            return self._state[0]

    def c_rn(self) -> np.ndarray | None:
        """The attitude of the same state as ``live``."""
        with self._cond:
            return self._state[1]

    def drain(self) -> None:
        """Wait until every queued batch is fed; raise the chain's error, if any."""
        with self._cond:
            while (self._queue or self._busy) and self._error is None \
                    and self._thread.is_alive():
                self._cond.wait(0.1)
            self._raise_error()

    def close(self) -> None:
        """Feed what is queued, then end the thread (an error stays for ``drain``)."""
        if not self._thread.is_alive():
            return
        with self._cond:
            self._queue.append(_STOP)
            self._cond.notify_all()
        self._thread.join()

    def result(self) -> dict[str, Any]:
        self.drain()
        return self.chain.result()

    def history(self) -> dict[str, Any]:
        self.drain()
        return self.chain.history()

    def set_truth(self, truth_fn: TruthFn | None) -> None:
        self.drain()
        self.chain.set_truth(truth_fn)

    @property
    def start_truth(self) -> Truth | None:
        self.drain()
        return self.chain.start_truth

    def _raise_error(self) -> None:
        """Raise the chain's error once (the caller holds the condition)."""
        if self._error is not None and not self._raised:
            self._raised = True
            raise self._error

    # -- the worker thread ------------------------------------------------------------------
    def _snapshot(self) -> tuple[LiveState, np.ndarray | None]:
        """The chain's live state and attitude; a display problem shows nothing (as
        bench/run_monitor.py treats the chain's own calls)."""
        try:
            state = dict(self.chain.live())
        except Exception:  # noqa: BLE001 - a display problem must not stop a run
            state = {}
        if state and self._fed_t_s is not None:
            state["imu_time_s"] = self._fed_t_s
        try:
            c_rn = self.chain.c_rn()
        except Exception:  # noqa: BLE001 - no attitude yet (before coarse alignment)
            c_rn = None
        return state, c_rn

    def _work(self) -> None:
        while True:
            with self._cond:
                while not self._queue:
                    self._cond.wait()
                item = self._queue.popleft()
                if item is _STOP:
                    self._cond.notify_all()
                    return
                if self._error is not None:
                    continue  # after an error: what was queued is dropped
                self._busy = True
            if item is _SNAPSHOT:
                state = self._snapshot()
                with self._cond:
                    self._state, self._busy = state, False
                    self._cond.notify_all()
                continue
            try:
                self.chain.feed(item)
                self._fed_t_s = float(item.time_s[-1])
            except BaseException as exc:  # noqa: BLE001 - raised in the runner's thread
                with self._cond:
                    self._error, self._busy = exc, False
                    self._queue.clear()
                    self._backlog = 0
                    self._cond.notify_all()
                continue
            with self._cond:
                self._backlog -= len(item)
                self._busy = False
                self._cond.notify_all()
