"""The run directory as a record from its first moment.

``check_out_dir`` refuses, before anything opens, an ``--out`` that would mix two runs
or cannot hold one (exit 2, naming it). ``RunRecord.start`` then writes ``config.toml``
(the resolved configuration), opens ``raw/`` and writes a ``result.json`` with
``status: "running"``, the
procedure, the start time and the configuration, before any device opens: whatever way
the process ends after that (kill -9 and power loss included), the directory says what
it was, and ``bench replay`` can process what it holds. ``finish`` writes the terminal
record over it. Every write is atomic (a temporary file renamed into place).
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import os
from collections.abc import Callable, Iterator
from pathlib import Path as FsPath
from typing import TYPE_CHECKING, Any, TypeVar

from bench.errors import ConfigError

if TYPE_CHECKING:
    from bench.settings import Config

T = TypeVar("T")

RUNNING = "running"


def check_out_dir(out_dir: str | os.PathLike, option: str = "--out",
                  why: str = "a run is never mixed with another") -> FsPath:
    """The output directory, if a run (or an export: ``why`` says why a directory in
    use is refused) may write there: new or empty, a directory, not under a file,
    a name the file system takes, and writable; else ConfigError (exit 2) naming it."""
    expected = "expected a new or empty directory"
    p = FsPath(out_dir)
    with _os_refusal(option, p, expected):
        return _check_out_dir(p, option, why, expected)


def check_out_file(out: FsPath, expected: str, replace: bool, option: str = "--out") -> None:
    """A file ``option`` may name: not a directory, not an existing file unless
    ``replace``, in an existing writable directory; else ConfigError (exit 2) saying
    ``expected`` ("a new path file")."""
    with _os_refusal(option, out, f"expected {expected}"):
        if out.is_dir():
            raise ConfigError(f"{option} {out}: is a directory; expected {expected}")
        if not replace and (out.exists() or out.is_symlink()):
            raise ConfigError(f"{option} {out}: the file exists (it is not overwritten; "
                              f"remove it first); expected {expected}")
        parent = out.parent
        ancestor = _existing_ancestor(parent)
        if not ancestor.is_dir():
            raise ConfigError(f"{option} {out}: {ancestor} is a file, not a directory; "
                              f"expected {expected}")
        if ancestor != parent:
            raise ConfigError(f"{option} {out}: the directory {parent} does not exist; "
                              f"expected {expected} in an existing directory")
        if not os.access(parent, os.W_OK | os.X_OK):
            raise ConfigError(f"{option} {out}: {parent} is not writable; "
                              f"expected {expected}")


@contextlib.contextmanager
def _os_refusal(option: str, p: FsPath, expected: str) -> Iterator[None]:
    """An OSError while judging ``p`` (a name too long, a loop of links, ...) as the one
    line of a ConfigError: the OS says why."""
    try:
        yield
    except OSError as exc:
        raise ConfigError(f"{option} {p}: cannot be used ({exc.strerror or exc}); "
                          f"{expected}") from None


def _existing_ancestor(p: FsPath) -> FsPath:
    """``p`` or its nearest ancestor that exists."""
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_out_dir(p: FsPath, option: str, why: str, expected: str) -> FsPath:
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{option} {p}: is a file; {expected}")
    if p.is_dir():
        try:
            if any(p.iterdir()):
                raise ConfigError(f"{option} {p}: the directory exists and is not empty "
                                  f"({why}); {expected}")
        except PermissionError:
            raise ConfigError(f"{option} {p}: the directory is not readable; "
                              f"{expected}") from None
    parent = _existing_ancestor(p)
    if not parent.is_dir():
        raise ConfigError(f"{option} {p}: {parent} is a file, not a directory; {expected}")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ConfigError(f"{option} {p}: {parent} is not writable; {expected}")
    _check_names(p, parent)
    return p


def _check_names(p: FsPath, existing: FsPath) -> None:
    """Each name still to be made under ``existing`` fits the file system's limit
    (``exists`` on a long name says False on some systems rather than failing)."""
    try:
        name_max = os.pathconf(existing, "PC_NAME_MAX")
    except (AttributeError, OSError, ValueError):  # no such limit here
        return
    for part in p.relative_to(existing).parts:
        if len(os.fsencode(part)) > name_max:  # as mkdir would say
            raise OSError(errno.ENAMETOOLONG, os.strerror(errno.ENAMETOOLONG))


def check_config_file(path: str | os.PathLike | None, what: str = "--config") -> None:
    """A config file that is not a readable UTF-8 text file: ConfigError naming it."""
    if path is None:
        return
    if not str(path).strip():
        raise ConfigError(f"{what}: an empty name; expected a TOML file")
    p = FsPath(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p}: is a directory; expected a TOML file")
    if not p.exists():
        raise ConfigError(f"{'config file' if what == '--config' else what} {p} does not "
                          f"exist")
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"{what} {p}: cannot be read ({exc.strerror}); expected a "
                          f"TOML file") from None
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):  # a UTF-16 byte-order mark
        raise ConfigError(f"{what} {p}: UTF-16 text; expected a TOML file in UTF-8 (save "
                          "it as UTF-8)")
    if data.startswith(b"\xef\xbb\xbf"):
        raise ConfigError(f"{what} {p}: starts with a UTF-8 byte-order mark, which TOML "
                          "does not allow; expected UTF-8 without it (save it without BOM)")
    if b"\x00" in data:
        raise ConfigError(f"{what} {p}: a binary file; expected a TOML text file")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{what} {p}: not UTF-8 text (byte {exc.start}); expected a "
                          f"TOML file in UTF-8") from None


def utc_now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


def write_atomic(path: FsPath, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a kill) never sees half a file."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class RunRecord:
    """result.json and config.toml of one run, from ``start`` to ``finish``. ``cfg`` is the
    resolved Config: its dict form is what config.toml and result.json record."""

    def __init__(self, out_dir: FsPath, procedure: str, backend: str,
                 cfg: Config | None) -> None:
        self.out_dir = FsPath(out_dir)
        self.procedure, self.backend, self.cfg = procedure, backend, cfg
        self.started_at = utc_now()

    def _create(self) -> None:
        from bench import pathfile, settings

        try:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            if self.cfg is not None:
                write_atomic(self.out_dir / "config.toml", settings.dumps(self.cfg))
                pathfile.keep_copy(self.cfg, self.procedure, self.out_dir)
        except OSError as exc:
            raise ConfigError(f"--out {self.out_dir}: cannot write there "
                              f"({exc.strerror or exc}); expected a writable "
                              f"directory") from None

    def start(self, open_raw: Callable[[], T]) -> T:
        """config.toml, the raw recording (``open_raw``, whose result is returned), then
        the ``running`` result.json, all before any device opens: a result.json always
        stands beside its raw/, so a kill at any moment leaves a directory that replays."""
        from bench.result import imu_group, write_result

        assert self.cfg is not None, "a run record starts from a resolved config"
        self._create()
        raw = open_raw()
        write_result(self.out_dir, {
            "procedure": self.procedure, "status": RUNNING,
            "reason": "the run has not ended (a result.json that stays so means the "
                      "process was killed)",
            "backend": self.backend, "started_at": self.started_at, "duration_s": 0.0,
            "imu": imu_group(self.cfg.settings.imu.rate_hz, 0, None), "config": self.cfg})
        return raw

    def result(self, status: str, reason: str | None, **kw: Any) -> dict:
        """The terminal result.json dict (cli.md), with the start time."""
        from bench.result import build_result, imu_group

        extra = {"started_at": self.started_at, **(kw.get("extra") or {})}
        rate_hz = self.cfg.settings.imu.rate_hz if self.cfg is not None else 0
        return build_result(self.procedure, status, reason, self.backend,
                            kw.get("duration_s", 0.0), kw.get("imu") or imu_group(rate_hz, 0, None),
                            kw.get("processing"), kw.get("truth"), extra)

    def write(self, result: dict) -> None:
        from bench.result import write_result

        if not self.out_dir.is_dir():
            self._create()
        write_result(self.out_dir, result)
