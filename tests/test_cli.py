"""The CLI contract (cli.md): exit codes and one-line messages for user errors, and the
procedure listing. Runs ``python -m bench`` as a user would."""

from __future__ import annotations

import json
import subprocess
import sys

import _forked
import pytest


def bench(*args: str, cwd=None, timeout: float = 60) -> subprocess.CompletedProcess:
    return _forked.run([sys.executable, "-m", "bench", *args], capture_output=True,
                       text=True, cwd=cwd, timeout=timeout)


@pytest.mark.parametrize("args, words", [
    (["--set", "sim.sed=2"], ["sim.sed", "seed"]),
    (["--set", "imu.rate_hz=2000"], ["imu.rate_hz", "100 to 1000"]),
    (["--set", "table.protocol=scpi"], ["table.protocol", "scpi-table"]),
    (["--set", "procedure.spin-check.dwel_s=1"], ["procedure.spin-check.dwel_s", "dwell_s"]),
    (["--config", ""], ["--config: an empty name", "expected a TOML file"]),
    (["--connect", "garbage://x"], ["--connect 'garbage://x'", "rerun+http://HOST:PORT/proxy"]),
    (["--speed", "1e-9"], ["speed = 1e-09", "at least 0.01"]),
])
def test_config_errors_exit_2_naming_the_key(tmp_path, args, words):
    out = tmp_path / "run"
    p = bench("run", "spin-check", "--sim", "--out", str(out), *args)
    assert p.returncode == 2, p.stderr
    err = p.stderr.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    for w in words:
        assert w in err
    assert not (out / "raw").exists()  # nothing was brought up


def test_config_file_typo_exit_2(tmp_path):
    f = tmp_path / "bench.toml"
    f.write_text("[imu]\nrate_hx = 200\n")
    p = bench("run", "spin-check", "--sim", "--config", str(f), "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "imu.rate_hx" in p.stderr and "rate_hz" in p.stderr


def test_unknown_procedure_exit_2_with_suggestion(tmp_path):
    p = bench("run", "spin-chek", "--sim", "--out", str(tmp_path / "o"))
    assert p.returncode == 2
    assert "'spin-chek'" in p.stderr and "'spin-check'" in p.stderr


def test_path_beyond_limits_exit_2_and_result_says_failed(tmp_path):
    # the spin check asks 40 deg/s on a table limited to 30 deg/s: refused before bring-up
    out = tmp_path / "o"
    p = bench("run", "spin-check", "--sim", "--out", str(out),
              "--set", "procedure.spin-check.rate_deg_s=40")
    assert p.returncode == 2, p.stderr
    assert "rate 40 deg/s" in p.stderr and "(0, 30]" in p.stderr
    res = json.loads((out / "result.json").read_text())
    assert res["status"] == "failed" and "rate 40" in res["reason"]
    assert not (out / "raw").exists()


def test_procedures_lists_durations():
    p = bench("procedures", "--json")
    assert p.returncode == 0, p.stderr
    entries = {e["name"]: e for e in json.loads(p.stdout)}
    # spin-check: dwell 1 + inner 90 deg at 30 deg/s, 30 deg/s^2 (4 s) + dwell 1 + outer
    # (4 s) + dwell 1 = 11 s by the trapezoid formula d/v + v/a
    assert entries["spin-check"]["duration_s"] == pytest.approx(11.0)
    assert entries["spin-check"]["moves"] == 2
    assert set(entries) >= {"self-calibration", "rotation-alignment", "nav-trial", "compare",
                            "calibration-19pos"}
    text = bench("procedures")
    assert "spin-check" in text.stdout and "11.0 s" in text.stdout


def test_help_lists_run_options():
    p = bench("run", "--help")
    assert p.returncode == 0
    for opt in ("--sim", "--config", "--out", "--seed", "--speed", "--live", "--connect",
                "--serve", "--set"):
        assert opt in p.stdout


def test_first_run_notice_only_on_a_fresh_checkout(tmp_path, monkeypatch):
    """The compile notice: a tree with no numba cache next to any compiled loop is a
    first run; one cached kernel anywhere means it is not; a NUMBA_CACHE_DIR elsewhere
    cannot be judged, so no notice."""
    from bench.session import KERNEL_MODULES, kernels_uncompiled

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    for rel in KERNEL_MODULES:
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text("")
    assert kernels_uncompiled(tmp_path) is True
    cache = tmp_path / "bench" / "nav" / "__pycache__"
    cache.mkdir()
    (cache / "_loop.navigate-40.py311.nbi").write_bytes(b"")
    assert kernels_uncompiled(tmp_path) is False
    (cache / "_loop.navigate-40.py311.nbi").unlink()
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    assert kernels_uncompiled(tmp_path) is False
