"""A run's compiled kernels: one specialisation each, and the world kernel compiled in a
child process on a cold numba cache (drivers/sim/kernels.py), so the run itself loads it."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Steps worlds of a still and a disturbed base (split slots, eval_at), decodes streams of
# both serial protocols and the can-imu frames, then lists every compiled dispatcher's
# signatures.
_EXERCISE = r"""
import json, sys
import numpy as np
from numba.core.registry import CPUDispatcher
from drivers.imu import can_imu_codec, frame_scan, kvh1750, load_decoder, stim300
from drivers.sim import _world_loop, _world_motion, kernels
from drivers.sim.scenario import SimSettings
from drivers.sim.world import World

for protocol in ("kvh1750", "stim300", "can-imu"):  # the empty inputs: the same signatures
    load_decoder(protocol)
    kernels.load_encoder(protocol)
for scenario in ("paper", "disturbed"):
    w = World(SimSettings.from_config({"sim": {"scenario": scenario}}))
    w.step(3)
    w.set_rate(1, 30.0, select_mode=True)
    w.move_by(2, 90.0)
    s = w.step(401)
    w.truth_at(1.234)
    dth, dv = s.dtheta_rad, s.dv_mps
    kvh1750.Decoder().feed(kvh1750.Encoder(200.0).encode(dth, dv))
    stim300.Decoder().feed(stim300.encode(dth, dv))
    ids, data = can_imu_codec.Encoder().encode_frames(dth, dv)
    can_imu_codec.Decoder().feed_frames(ids, np.zeros(len(ids), bool), data)
out = {}
for mod in (_world_loop, _world_motion, frame_scan, kvh1750, can_imu_codec):
    for name, obj in vars(mod).items():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == mod.__name__:
            out[mod.__name__ + "." + name] = [str(sig) for sig in obj.signatures]
print(json.dumps(out))
"""


def _python(code: str, env: dict | None = None) -> str:
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=ROOT, env=env, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    return r.stdout


def test_every_kernel_of_a_run_has_one_specialisation() -> None:
    """Literal arguments, int32/int64 or C/A layouts would each compile a kernel again."""
    sigs = json.loads(_python(_EXERCISE).splitlines()[-1])
    used = {k: v for k, v in sigs.items() if v}
    assert "drivers.sim._world_loop._run" in used and "drivers.imu.frame_scan._scan" in used
    assert {k: len(v) for k, v in used.items()} == {k: 1 for k in used}, used


_BEHIND = """
import os, threading
from drivers.sim import kernels
aside = kernels.CompiledAside()
print("forked" if aside._child.forked else "spawned", int(aside.compiling))
def where():
    me = threading.current_thread() is threading.main_thread()
    print("caller" if me else "thread",
          os.getpriority(os.PRIO_PROCESS, threading.get_native_id()))
aside.behind(where)
try:
    aside.behind(lambda: 1 / 0)
except ZeroDivisionError:
    print("raised")
aside.close(stop=True)  # the children are killed: nothing is left compiling
print(int(aside.compiling))
"""


@pytest.mark.slow
@pytest.mark.parametrize("child", ["fork", "spawn"])
def test_world_kernel_compiled_aside_is_loaded_from_the_cache(tmp_path: Path,
                                                              child: str) -> None:
    """On an empty cache children (two forks; a new interpreter when a thread runs)
    compile the world kernel; a later process finds it cached (no child) and its first step is a
    cache load, not a compile."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    thread = ("import threading; threading.Thread(target=__import__('time').sleep, "
              "args=(60,), daemon=True).start()\n" if child == "spawn" else "")
    # the empty cache holds no kernel (asked in the process that then compiles)
    made = _python(thread + "from drivers.sim import kernels\n"
                   "print(kernels.world_kernel_cached())\n"
                   "c = kernels.start_world_compile()\n"
                   "print('fork' if c.forked else 'spawn', c.wait())\n", env)
    assert made.split() == ["False", child, "0"]
    # this process's own compiles, while children compile: behind them when forked, in
    # a thread of lower priority; an error in them is this process's error
    from drivers.sim import kernels

    fresh = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba-behind"))

    behind = _python(thread + _BEHIND, fresh).split()
    if child == "fork":
        assert behind == ["forked", "1", "thread", str(kernels.BEHIND_NICE + os.nice(0)),
                          "raised", "0"]
    else:
        assert behind == ["spawned", "1", "caller", str(os.nice(0)), "raised", "0"]
    # a later process (asked in the process that then steps a world): cached, no
    # child, a cache load; nothing but `made` wrote this cache (the above had its own)
    stats = _python("from drivers.sim import _world_loop, kernels\n"
                    "print(kernels.world_kernel_cached())\n"
                    "from drivers.sim.scenario import SimSettings\n"
                    "from drivers.sim.world import World\n"
                    "with kernels.CompiledAside():\n"
                    "    assert kernels.start_world_compile() is None\n"
                    "World(SimSettings.from_config(None)).step(5)\n"
                    "s = _world_loop._run.stats\n"
                    "print(sum(s.cache_hits.values()), sum(s.cache_misses.values()))\n", env)
    assert stats.split() == ["True", "1", "0"]


@pytest.mark.slow
def test_world_helpers_compiled_apart_take_the_kernels_signatures(tmp_path: Path) -> None:
    """The helpers the first child compiles are the ones the kernel calls: compiling the
    kernel afterwards loads each of them from the cache (a hit) and compiles none again."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    _python("from drivers.sim import kernels; kernels.compile_helpers()", env)
    stats = json.loads(_python(
        "import json\n"
        "from drivers.sim import kernels\n"
        "from drivers.sim.scenario import SimSettings\n"
        "from drivers.sim.world import World\n"
        "World(SimSettings.from_config({'sim': {'scenario': 'disturbed'}})).step(5)\n"
        "print(json.dumps({d.py_func.__name__: [sum(d.stats.cache_hits.values()),\n"
        "                  sum(d.stats.cache_misses.values())] for d, _ in kernels._helpers()}))\n",
        env).splitlines()[-1])
    assert stats and stats == {name: [1, 0] for name in stats}, stats
    assert set(stats) == {"_axis_trig", "_attitude", "_core"}
