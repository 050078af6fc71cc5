"""The forked bench commands of the suite (tests/_forked.py) behave as new interpreters
do: checked against ``subprocess`` running the same command in a new one."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import _forked
import pytest

BENCH = _forked.BENCH


@pytest.mark.parametrize("args", [["procedures", "--json"], ["run", "--bogus"],
                                  ["table", "status"]])
def test_output_and_exit_code_are_a_new_interpreters(args):
    with _forked.Popen(BENCH + args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                       text=True) as p:
        assert isinstance(p, _forked._ForkedPopen)
        out, err = p.communicate(timeout=60)
    forked = subprocess.CompletedProcess(p.args, p.returncode, out, err)
    fresh = subprocess.run(BENCH + args, capture_output=True, text=True, timeout=60)
    assert (forked.returncode, forked.stdout, forked.stderr) == \
        (fresh.returncode, fresh.stdout, fresh.stderr)


def test_the_child_has_the_callers_directory_environment_and_streams(tmp_path):
    """A relative ``--out`` lands in ``cwd``; an environment variable read at run time
    (the progress interval) is the caller's; stderr to a file, stdout to a pipe."""
    err = tmp_path / "err.txt"
    env = {**os.environ, "BENCH_PROGRESS_EVERY_S": "0.05"}
    with open(err, "w") as f:
        p = _forked.run(BENCH + ["path", "export", "spin-check", "--out", "p.toml"],
                        cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=f, text=True,
                        timeout=60)
    assert p.returncode == 0, err.read_text()
    assert (tmp_path / "p.toml").is_file()
    # 11 s of path paced at 5x: about 2 s, one progress line at most at the default 5 s
    run = _forked.run(BENCH + ["run", "spin-check", "--sim", "--speed", "5", "--out", "r"],
                      cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "r" / "result.json").is_file()
    shown = [ln for ln in run.stdout.splitlines() if "/11.0 s" in ln]
    assert len(shown) >= 5
    assert "11.0/11.0 s" in shown[-1] and "100%" in shown[-1]  # where the run stopped


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 3), (signal.SIGKILL, -9)])
def test_a_signal_reaches_the_child_and_its_status_comes_back(sig, code):
    with _forked.Popen(BENCH + ["sim", "serve", "table", "--tcp", "127.0.0.1:0"],
                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as p:
        try:
            assert isinstance(p, _forked._ForkedPopen)
            assert p.stdout is not None and p.stdout.readline().startswith("socket://")
            assert p.poll() is None
            p.send_signal(sig)
            assert p.wait(timeout=30) == code
        finally:
            if p.poll() is None:
                p.kill()


@pytest.mark.parametrize("cmd, options", [(BENCH + ["--version"], {"preexec_fn": os.getpid}),
                                          (BENCH + ["campaign", "--help"], {}),
                                          ([sys.executable, "-c", "pass"], {})])
def test_commands_it_cannot_fork_run_in_a_new_interpreter(cmd, options):
    with _forked.Popen(cmd, stdout=subprocess.DEVNULL, **options) as p:
        assert type(p) is subprocess.Popen
    assert p.returncode == 0


def test_a_forked_copy_of_the_test_process_leaves_the_servers_alone():
    """A test that forks (the in-process device tests do) has a copy of the servers'
    handles: its exit hooks must neither kill them nor remove their sockets."""
    assert _forked.run(BENCH + ["--version"], capture_output=True).returncode == 0
    pid = os.fork()
    if pid == 0:
        try:
            _forked._close_servers()
        finally:
            os._exit(0)
    os.waitpid(pid, 0)
    again = _forked.run(BENCH + ["--version"], capture_output=True, text=True)
    assert again.returncode == 0 and again.stdout.startswith("rins-bench")
