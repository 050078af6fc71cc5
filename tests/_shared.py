"""Results computed once per test session and shared by the tests (and the pytest-xdist
workers) that need the same one, through a file lock: the first to ask computes, the
others wait for it and read what it wrote (tests/hil/conftest.py's runs, and
``shared_json``)."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest


def shared_root(factory: pytest.TempPathFactory) -> Path:
    """The directory every worker of this session sees (one per test run)."""
    uid = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    base = factory.getbasetemp()
    root = base.parent / f"shared-{uid}" if uid else base / "shared"
    root.mkdir(parents=True, exist_ok=True)
    return root


@contextlib.contextmanager
def exclusive(root: Path, name: str) -> Iterator[None]:
    """Held by one worker at a time: the making of the shared result ``name``."""
    with open(root / f"{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        yield


def shared_json(factory: pytest.TempPathFactory, key: Any, make: Callable[[], Any]) -> Any:
    """``make()`` (a JSON value: floats round-trip exactly) computed once per session
    for ``key`` (any JSON value naming every input of ``make``), read back by every
    later caller."""
    text = json.dumps(key, sort_keys=True)
    name = "json-" + hashlib.sha256(text.encode()).hexdigest()[:24]
    root = shared_root(factory)
    done = root / f"{name}.json"
    with exclusive(root, name):
        if not done.exists():
            tmp = done.with_suffix(f".{os.getpid()}")
            tmp.write_text(json.dumps({"key": text, "value": make()}))
            os.replace(tmp, done)
        got = json.loads(done.read_text())
    assert got["key"] == text, (got["key"], text)  # a hash collision: never silently
    return got["value"]
