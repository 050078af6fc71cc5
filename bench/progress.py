"""The technician's progress line: phase, IMU time against the total, ETA, and the
current 1-sigma of key estimates (from ``chain.live()``).

On a terminal it is one live line drawn by rich; otherwise (CI logs, pipes) a plain line
every ``every_s`` seconds of wall time, so logs stay readable.
"""

from __future__ import annotations

import os
import sys
import time
from typing import IO, Any


def _flat_sigma(sigma: Any, prefix: str = "") -> list[tuple[str, float]]:
    out: list[tuple[str, float]] = []
    if isinstance(sigma, dict):
        for k, v in sigma.items():
            out += _flat_sigma(v, f"{prefix}{k}." if isinstance(v, dict) else f"{prefix}{k}")
    elif isinstance(sigma, (int, float)):
        out.append((prefix, float(sigma)))
    return out


def format_line(phase: str, t_s: float, total_s: float, eta_s: float | None,
                sigma: dict | None, max_sigmas: int = 4) -> str:
    """One progress line, e.g. ``calibration  120.0/615.0 s  19%  ETA 9 s  1σ dKgx 0.8``."""
    pct = 100.0 * t_s / total_s if total_s > 0 else 0.0
    parts = [f"{phase or '-':<14}", f"{t_s:7.1f}/{total_s:.1f} s", f"{pct:3.0f}%"]
    parts.append(f"ETA {eta_s:.0f} s" if eta_s is not None else "ETA -")
    items = _flat_sigma(sigma or {})[:max_sigmas]
    if items:
        parts.append("1σ " + " ".join(f"{k} {v:.3g}" for k, v in items))
    return "  ".join(parts)


class Progress:
    """Progress display; ``update`` is cheap and may be called for every batch."""

    def __init__(self, procedure: str, total_s: float, stream: IO[str] | None = None,
                 every_s: float = 5.0, enabled: bool = True) -> None:
        self.procedure = procedure
        self.total_s = float(total_s)
        self.stream = stream or sys.stdout
        # a parent that reads the plain lines (compare reads its legs') may ask for more
        self.every_s = float(os.environ.get("BENCH_PROGRESS_EVERY_S", every_s))
        self.enabled = enabled
        self._t0 = time.monotonic()
        self._last_print = -1e9
        self._last_line = ""
        self._printed_line = ""
        self._live = None
        self._text = None
        if enabled and getattr(self.stream, "isatty", lambda: False)():
            try:
                from rich.console import Console
                from rich.live import Live
                from rich.text import Text

                self._text = Text(f"{procedure}: starting")
                self._live = Live(self._text, console=Console(file=self.stream),
                                  refresh_per_second=4, transient=False)
                self._live.start()
            except Exception:  # noqa: BLE001 - a display problem must not stop a run
                self._live = None

    def eta_s(self, t_s: float) -> float | None:
        wall = time.monotonic() - self._t0
        if t_s <= 0 or wall <= 0:
            return None
        return max(0.0, wall * (self.total_s - t_s) / t_s)

    def update(self, t_s: float, live: dict | None = None) -> None:
        if not self.enabled:
            return
        live = live or {}
        line = format_line(str(live.get("phase", "")), t_s, self.total_s, self.eta_s(t_s),
                           live.get("sigma"))
        self._last_line = line
        if self._live is not None and self._text is not None:
            self._text.plain = f"{self.procedure}: {line}"
            return
        now = time.monotonic()
        if now - self._last_print >= self.every_s:
            self._last_print = now
            self._print(line)

    def _print(self, line: str) -> None:
        self._printed_line = line
        print(f"{self.procedure}: {line}", file=self.stream, flush=True)

    def close(self, final: str | None = None) -> None:
        """End the display. A plain log gets the last state if its line was not printed
        yet, so a log (and a parent reading it) always ends where the run stopped."""
        if self._live is None and self.enabled and self._last_line != self._printed_line:
            self._print(self._last_line)
        if self._live is not None:
            try:
                self._live.stop()
            except Exception:  # noqa: BLE001
                pass
            self._live = None
        if self.enabled and final:
            print(f"{self.procedure}: {final}", file=self.stream, flush=True)
