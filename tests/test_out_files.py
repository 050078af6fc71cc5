"""Where ``bench export``, ``bench path export``, ``bench path plot`` and ``bench run``
write, and what they refuse: an ``--out`` that is a file, under a file, in a read-only
directory, already used, empty or too long a name is one line and exit 2, with nothing
written; ``bench path check`` names a missing key; ``bench imu read --baudrate`` takes a
positive integer. Runs ``python -m bench`` as a user would."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import _forked
import pytest
from _cli import one_line_error
from _runs import recorded_dir

from bench.errors import ConfigError
from bench.run_record import check_out_dir

SPIN_FILE = str(Path(__file__).resolve().parents[1] / "procedures" / "paths"
                / "spin-check.toml")
LONG = "d" * 300  # longer than any file system's name limit (255 bytes)


def bench(*args: str, cwd=None, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    return _forked.run([*prefix, sys.executable, "-m", "bench", *args], capture_output=True,
                       text=True, cwd=cwd, timeout=120)


def read_only_dir(tmp_path: Path) -> tuple[Path, tuple[str, ...]]:
    """A directory this process cannot write into, and the prefix that makes it so for a
    command: root writes anywhere (CAP_DAC_OVERRIDE) unless that capability is dropped."""
    d = tmp_path / "read-only"
    d.mkdir()
    d.chmod(0o555)
    if os.geteuid() != 0:
        return d, ()
    if shutil.which("setpriv") is None:
        pytest.skip("root without setpriv: cannot take away the right to write")
    prefix = ("setpriv", "--bounding-set=-dac_override,-dac_read_search")
    probe = subprocess.run([*prefix, "touch", str(d / "probe")], capture_output=True)
    if probe.returncode == 0:
        pytest.skip("setpriv here does not take away root's right to write")
    return d, prefix


# bench export --------------------------------------------------------------------------

@pytest.mark.parametrize("case", ["file", "under-a-file", "not-empty", "long-name"])
def test_export_refuses_an_out_that_cannot_take_it(tmp_path, case):
    run = recorded_dir(tmp_path)
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    used = tmp_path / "used"
    used.mkdir()
    (used / "notes.txt").write_text("someone's notes\n")
    out, word = {"file": (a_file, "is a file"),
                 "under-a-file": (a_file / "sub", "is a file, not a directory"),
                 "not-empty": (used, "not empty"),
                 "long-name": (tmp_path / LONG, "File name too long")}[case]
    p = bench("export", str(run), "--format", "csv", "--out", str(out))
    one_line_error(p, str(out), word)
    assert a_file.read_text() == "x"
    assert sorted(f.name for f in used.iterdir()) == ["notes.txt"]


def test_export_refuses_a_read_only_directory(tmp_path):
    run = recorded_dir(tmp_path)
    ro, prefix = read_only_dir(tmp_path)
    p = bench("export", str(run), "--format", "psins", "--out", str(ro / "x"), prefix=prefix)
    one_line_error(p, str(ro / "x"), "not writable")


def test_export_twice_into_one_directory_is_refused_the_second_time(tmp_path):
    run = recorded_dir(tmp_path)
    out = tmp_path / "exported"
    p = bench("export", str(run), "--format", "csv", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert sorted(f.name for f in out.iterdir()) == ["imu.csv", "table.csv"]
    before = {f.name: f.stat().st_mtime_ns for f in out.iterdir()}
    for fmt in ("csv", "psins"):
        one_line_error(bench("export", str(run), "--format", fmt, "--out", str(out)),
                       str(out), "not empty")
    assert {f.name: f.stat().st_mtime_ns for f in out.iterdir()} == before
    # the default RUN_DIR/export too: once, then refused
    assert bench("export", str(run), "--format", "psins").returncode == 0
    one_line_error(bench("export", str(run), "--format", "csv"), "export", "not empty")
    assert sorted(f.name for f in (run / "export").iterdir()) == ["imu.mat"]


def test_export_into_an_empty_directory_writes(tmp_path):
    run = recorded_dir(tmp_path)
    out = tmp_path / "empty"
    out.mkdir()
    p = bench("export", str(run), "--format", "psins", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert str(out / "imu.mat") in p.stdout and (out / "imu.mat").is_file()


# bench run --out -----------------------------------------------------------------------

def test_run_with_an_empty_out_is_refused_and_writes_nothing(tmp_path):
    p = bench("run", "spin-check", "--sim", "-q", "--out", "", cwd=tmp_path)
    one_line_error(p, "--out", "empty")
    assert list(tmp_path.iterdir()) == []  # no runs/<procedure>-<timestamp>


@pytest.mark.parametrize("command", [
    ["campaign", "run", "SPEC"], ["campaign", "replay", "RUN"], ["replay", "RUN"],
    ["path", "design", "--budget-s", "600"]])
def test_every_out_refuses_an_empty_name(tmp_path, command):
    """An empty --out would be the current directory: refused before anything runs."""
    spec = Path(__file__).resolve().parent.parent / "campaigns" / "selfcal-realistic.toml"
    args = [str(spec) if a == "SPEC" else str(tmp_path) if a == "RUN" else a
            for a in command]
    p = bench(*args, "--out", "", cwd=tmp_path)
    one_line_error(p, "--out", "empty")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("tail", [LONG, f"{LONG}/run", f"new/{LONG}/run"])
def test_run_with_too_long_a_name_in_out_is_refused(tmp_path, tail):
    out = tmp_path / tail
    p = bench("run", "spin-check", "--sim", "-q", "--out", str(out))
    one_line_error(p, "--out", "File name too long")
    assert list(tmp_path.iterdir()) == []


def test_check_out_dir_names_a_name_too_long_in_process(tmp_path):
    with pytest.raises(ConfigError, match="File name too long"):
        check_out_dir(tmp_path / "a" / LONG)
    assert check_out_dir(tmp_path / "a" / ("d" * 200)) == tmp_path / "a" / ("d" * 200)


def _a_file_and_a_dir(tmp_path: Path) -> tuple[Path, Path]:
    """An ordinary file and an empty directory, the two --out a path command refuses."""
    a_file = tmp_path / "a-file"
    a_file.write_text("x")
    a_dir = tmp_path / "a-dir"
    a_dir.mkdir()
    return a_file, a_dir


# bench path export ---------------------------------------------------------------------

@pytest.mark.parametrize("case", ["directory", "under-a-file", "existing", "no-directory",
                                  "long-name"])
def test_path_export_refuses_an_out_it_cannot_or_must_not_write(tmp_path, case):
    a_file, a_dir = _a_file_and_a_dir(tmp_path)
    out, word = {"directory": (a_dir, "is a directory"),
                 "under-a-file": (a_file / "x.toml", "is a file, not a directory"),
                 "existing": (a_file, "exists"),
                 "no-directory": (tmp_path / "nope" / "x.toml", "does not exist"),
                 "long-name": (tmp_path / f"{LONG}.toml", "File name too long")}[case]
    p = bench("path", "export", "spin-check", "--out", str(out))
    one_line_error(p, str(out), word)
    assert a_file.read_text() == "x" and list(a_dir.iterdir()) == []


def test_path_export_writes_a_new_file_once(tmp_path):
    out = tmp_path / "p.toml"
    p = bench("path", "export", "spin-check", "--out", str(out))
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    out.write_text(text + "# my edits\n")
    one_line_error(bench("path", "export", "spin-check", "--out", str(out)), str(out),
                   "exists")
    assert out.read_text() == text + "# my edits\n"


def test_path_export_refuses_a_read_only_directory(tmp_path):
    ro, prefix = read_only_dir(tmp_path)
    out = ro / "p.toml"
    p = bench("path", "export", "spin-check", "--out", str(out), prefix=prefix)
    one_line_error(p, str(out), "not writable")


# bench path plot -----------------------------------------------------------------------

def test_path_plot_names_the_file_it_writes(tmp_path):
    bare = tmp_path / "figure"  # matplotlib adds .png: the message says so
    p = bench("path", "plot", SPIN_FILE, "--out", str(bare))
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip() == f"wrote {bare}.png"
    assert sorted(f.name for f in tmp_path.iterdir()) == ["figure.png"]
    svg = tmp_path / "figure.svg"
    p = bench("path", "plot", SPIN_FILE, "--out", str(svg))
    assert p.returncode == 0 and p.stdout.strip() == f"wrote {svg}", p.stderr
    assert svg.read_text().lstrip().startswith("<?xml")
    again = bench("path", "plot", SPIN_FILE, "--out", str(bare) + ".png")  # a figure: redrawn
    assert again.returncode == 0, again.stderr


@pytest.mark.parametrize("case", ["directory", "under-a-file", "no-directory",
                                  "not-an-image"])
def test_path_plot_refuses_an_out_it_cannot_write(tmp_path, case):
    a_file, a_dir = _a_file_and_a_dir(tmp_path)
    out, word = {"directory": (a_dir, "is a directory"),
                 "under-a-file": (a_file / "p.png", "is a file, not a directory"),
                 "no-directory": (tmp_path / "nope" / "p.png", "does not exist"),
                 "not-an-image": (tmp_path / "p.v2", ".png")}[case]
    one_line_error(bench("path", "plot", SPIN_FILE, "--out", str(out)), str(out), word)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["a-dir", "a-file"]
    assert list(a_dir.iterdir()) == []


# bench path check ----------------------------------------------------------------------

@pytest.mark.parametrize("text, words", [
    ("", ["empty", "missing key format_version", "expected 1"]),
    ('name = "x"\n', ["missing key format_version", "expected 1"]),
    ('format_version = 1\nsteps = [{ dwell_s = 1.0 }]\n', ["missing key name"]),
    ('format_version = 1\nname = "x"\n', ["missing key steps"]),
    ('format_version = 2\nname = "x"\n', ["format_version = 2, expected 1"]),
])
def test_path_check_names_a_missing_key(tmp_path, text, words):
    f = tmp_path / "p.toml"
    f.write_text(text)
    err = one_line_error(bench("path", "check", str(f)), str(f), *words)
    assert "None" not in err


# bench imu read --baudrate -------------------------------------------------------------

@pytest.mark.parametrize("value", ["-1", "0", "fast", "1.5"])
def test_imu_read_baudrate_is_a_positive_integer(value):
    p = bench("imu", "read", "--port", "/dev/ttyS0", "--protocol", "kvh1750",
              "--baudrate", value, "--seconds", "1")
    one_line_error(p, "--baudrate", f"'{value}'", "integer > 0")
