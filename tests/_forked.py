"""``python -m bench ...`` as a process forked from a pre-imported one, for the tests.

Most of a short ``bench`` command's CPU is its imports (numba, rerun, matplotlib, the
settings schema): about 3 s of a 3.5 s spin-check. The suite starts a few hundred of
them. Here each pytest worker starts one server per import-time environment that
imports every shipped module and loads the wire runs' compiled loops once, then forks
a child per command. The child is a real process with its own pid, standard streams,
working directory, environment, exit status and signals, and runs ``bench/__main__.py``
exactly as ``python -m bench`` does; only the imports and the loading were done before
the fork.

What is not the same, and so stays on a new interpreter (``subprocess``): the imports
themselves (tests/test_startup_imports.py; a signal in start-up, tests/hil/test_signals.py
``fresh``), the hash seed (one run of each pair in tests/hil/test_wire_determinism.py is
fresh), ``preexec_fn``, ``pass_fds``, and the Dask campaigns (whose workers are spawned
interpreters). A command this cannot fork runs through ``subprocess.Popen`` unchanged.
"""

from __future__ import annotations

import atexit
import inspect
import json
import os
import select
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH = [sys.executable, "-m", "bench"]
# read once when an interpreter starts or a library is imported: a command whose value
# differs from a server's needs a server of its own
_IMPORT_TIME_PREFIXES = ("PYTHON", "NUMBA_", "OPENBLAS_", "OMP_", "MKL_", "MPL", "LD_")
_UNFORKED_OPTIONS = ("preexec_fn", "pass_fds", "shell", "user", "group", "extra_groups",
                     "umask", "executable", "process_group")
_SIGNATURE = inspect.signature(subprocess.Popen._execute_child)  # type: ignore[attr-defined]
_STATUS = struct.Struct("<q")  # the pid
_ENDED = struct.Struct("<qd")  # wait status, CPU seconds of the child and its reaped ones
START_TIMEOUT_S = 600.0


def run(cmd: list[str], *, input: str | bytes | None = None, timeout: float | None = None,
        check: bool = False, capture_output: bool = False,
        **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run`` of a bench command, forked when it can be."""
    if capture_output:
        kwargs["stdout"] = kwargs["stderr"] = subprocess.PIPE
    if input is not None:
        kwargs["stdin"] = subprocess.PIPE
    with Popen(cmd, **kwargs) as p:
        try:
            out, err = p.communicate(input, timeout=timeout)
        except BaseException:
            p.kill()
            p.wait()
            raise
    done = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    if check:
        done.check_returncode()
    return done


def Popen(cmd: list[str], **kwargs: Any) -> subprocess.Popen:  # noqa: N802 (subprocess's name)
    """``subprocess.Popen`` of a bench command, forked when it can be."""
    env = kwargs.get("env")
    forkable = (list(cmd[:3]) == BENCH and len(cmd) > 3 and cmd[3] != "campaign"
                and not any(kwargs.get(k) for k in _UNFORKED_OPTIONS))
    if not forkable:
        return subprocess.Popen(cmd, **kwargs)
    return _ForkedPopen(_server(dict(os.environ if env is None else env)), cmd, **kwargs)


class _ForkedPopen(subprocess.Popen):
    """A ``Popen`` whose child the server forks: the standard streams are handed over a
    Unix socket, and the exit status comes back on it."""

    def __init__(self, server: _Server, cmd: list[str], **kwargs: Any) -> None:
        self._server = server
        self._reply: socket.socket | None = None
        self.cpu_s: float | None = None  # user + system, once it has ended
        super().__init__(cmd, **kwargs)

    def _execute_child(self, *args: Any) -> None:  # type: ignore[override]
        a = _SIGNATURE.bind(self, *args).arguments
        streams = [a["p2cread"], a["c2pwrite"], a["errwrite"]]
        fds = [fd if fd != -1 else i for i, fd in enumerate(streams)]
        env = dict(os.environ if a["env"] is None else a["env"])
        request = {"argv": list(a["args"][3:]), "cwd": str(a["cwd"] or os.getcwd()),
                   "env": env, "new_session": bool(a["start_new_session"])}
        reply = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        try:
            self._server.connect(reply)
            socket.send_fds(reply, [json.dumps(request).encode()], fds)
            self.pid = _STATUS.unpack(reply.recv(_STATUS.size))[0]
        except BaseException:
            reply.close()
            raise
        finally:  # the child has its copies now, as after subprocess's own fork
            devnull = getattr(self, "_devnull", None)
            for child_end, parent_end in ((a["p2cread"], a["p2cwrite"]),
                                          (a["c2pwrite"], a["c2pread"]),
                                          (a["errwrite"], a["errread"])):
                if child_end != -1 and parent_end != -1 and child_end != devnull:
                    os.close(child_end)
            if devnull is not None:
                os.close(devnull)
            self._closed_child_pipe_fds = True
        self._reply = reply
        self._child_created = True

    def _try_wait(self, wait_flags: int) -> tuple[int, int]:
        reply = self._reply
        assert reply is not None  # its status is read once, and returncode set with it
        if wait_flags & os.WNOHANG and not select.select([reply], [], [], 0)[0]:
            return 0, 0
        data = reply.recv(_ENDED.size)
        reply.close()
        self._reply = None
        if len(data) != _ENDED.size:  # the server's waiter died: nothing is known
            raise ChildProcessError(f"no exit status for bench pid {self.pid}")
        status, self.cpu_s = _ENDED.unpack(data)
        return self.pid, status

    def _internal_poll(self, _deadstate: int | None = None, **_: Any) -> int | None:
        if self.returncode is None and self._waitpid_lock.acquire(False):
            try:
                if self.returncode is None:
                    pid, status = self._try_wait(os.WNOHANG)
                    if pid == self.pid:
                        self._handle_exitstatus(status)
            except OSError:
                if _deadstate is None:  # a lost status is an error, not a running child
                    raise
                self.returncode = _deadstate
            finally:
                self._waitpid_lock.release()
        return self.returncode


class _Server:
    """One forking server, started with one import-time environment."""

    def __init__(self, env: dict[str, str]) -> None:
        self.owner_pid = os.getpid()
        # removed by close() only: a finalizer would also run in a forked copy's exit
        self._dir = tempfile.mkdtemp(prefix="bench-forked-")
        self.address = os.path.join(self._dir, "socket")
        log = open(os.path.join(self._dir, "server.log"), "wb")  # noqa: SIM115
        self._process = subprocess.Popen(
            [sys.executable, __file__, self.address], env=env, cwd=ROOT,
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=log,
            start_new_session=True)
        log.close()
        assert self._process.stdout is not None
        # its imports and kernel loads: about 3 CPU-s (a kernel not in the cache compiles)
        up = select.select([self._process.stdout], [], [], START_TIMEOUT_S)[0]
        ready = self._process.stdout.readline() if up else b""
        if ready != b"ready\n":
            self._process.kill()
            raise RuntimeError(f"the forking server did not start: {self._log()}")

    def connect(self, sock: socket.socket) -> None:
        try:
            sock.connect(self.address)
        except OSError as exc:  # it has died: what it said last
            raise RuntimeError(f"the forking server is gone ({exc}): {self._log()}") from exc

    def _log(self) -> str:
        return Path(self._dir, "server.log").read_text(errors="replace")[-2000:]

    def close(self) -> None:
        self._process.kill()
        self._process.wait()
        shutil.rmtree(self._dir, ignore_errors=True)


_SERVERS: dict[tuple[tuple[str, str], ...], _Server] = {}
_LOCK = threading.Lock()


def _server(env: dict[str, str]) -> _Server:
    key = tuple(sorted((k, v) for k, v in env.items() if k.startswith(_IMPORT_TIME_PREFIXES)))
    with _LOCK:
        if key not in _SERVERS:
            _SERVERS[key] = _Server(env)
        return _SERVERS[key]


@atexit.register
def _close_servers() -> None:
    for server in _SERVERS.values():
        if server.owner_pid == os.getpid():  # not in a forked copy of the test process
            server.close()


# ---- the server -------------------------------------------------------------------------

def _preload() -> None:
    """Import every shipped module but the campaign's (Dask starts threads), and load
    the compiled loops."""
    import importlib
    import pkgutil

    from _kernels import load_device_kernels, load_world_kernel

    for package in ("bench", "drivers", "procedures"):
        module = importlib.import_module(package)
        for info in pkgutil.walk_packages(module.__path__, f"{package}."):
            if "campaign" not in info.name and not info.name.endswith("__main__"):
                importlib.import_module(info.name)
    for name in ("can", "cantools", "canopen", "serial", "rerun", "matplotlib.figure"):
        importlib.import_module(name)
    load_device_kernels()
    load_world_kernel()
    if threading.active_count() != 1:
        raise RuntimeError(f"threads after the imports: {threading.enumerate()}")


def _serve(address: str) -> list[str]:
    """Fork a child per request; return its argv in the child, never in the server."""
    import gc
    import signal

    _preload()
    gc.collect()
    gc.freeze()  # the children share the imported objects' pages
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    listener.bind(address)
    listener.listen(64)
    signal.signal(signal.SIGCHLD, signal.SIG_IGN)  # the waiters reap themselves
    parent = os.getppid()
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    while os.getppid() == parent:  # the pytest worker that started it is alive
        if not select.select([listener], [], [], 1.0)[0]:
            continue
        conn, _ = listener.accept()
        message, fds, _, _ = socket.recv_fds(conn, 1 << 20, 3)
        if os.fork() == 0:  # the waiter: forks the command, reports its pid and status
            listener.close()
            signal.signal(signal.SIGCHLD, signal.SIG_DFL)
            request = json.loads(message)
            pid = os.fork()
            if pid == 0:
                conn.close()
                return _become(request, fds)
            try:
                for fd in fds:
                    os.close(fd)
                conn.send(_STATUS.pack(pid))
                _, status, usage = os.wait4(pid, 0)
                conn.send(_ENDED.pack(status, usage.ru_utime + usage.ru_stime))
            finally:  # a caller gone away has nothing to be told
                os._exit(0)
        conn.close()
        for fd in fds:
            os.close(fd)
    os._exit(0)


def _become(request: dict, fds: list[int]) -> list[str]:
    """In the forked child: take the caller's streams, directory and environment."""
    if request["new_session"]:
        os.setsid()
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
    for fd in set(fds):
        if fd > 2:
            os.close(fd)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    sys.path[0] = request["cwd"]  # where ``python -m`` looks first
    _reopen_streams()
    return ["-m", *request["argv"]]


def _reopen_streams() -> None:
    """New ``sys.stdin/stdout/stderr`` on the new descriptors, buffered as a fresh
    interpreter buffers them (stdout by line on a terminal, stderr by line always)."""
    import io

    for fd, name in enumerate(("stdin", "stdout", "stderr")):
        old = getattr(sys, name)
        raw = open(fd, "rb" if fd == 0 else "wb", closefd=False)  # noqa: SIM115
        stream = io.TextIOWrapper(raw, encoding=old.encoding, errors=old.errors,
                                  line_buffering=fd == 2 or (fd == 1 and os.isatty(fd)))
        setattr(sys, name, stream)
        setattr(sys, f"__{name}__", stream)


if __name__ == "__main__":
    import runpy

    sys.argv = _serve(sys.argv[1])
    runpy.run_module("bench", run_name="__main__", alter_sys=True)
