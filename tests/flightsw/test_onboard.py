"""The onboard start: ``flightsw run`` flies from the built gain schedule with
neither the simulator nor numba importable in its process.

The simulator is a separate process here (``sim serve``), as the aircraft is
on the real vehicle; the flight software's process blocks every import of
``sim`` and ``numba`` (a meta-path finder that raises ImportError) and
reports what it loaded.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from flightsw.flightlog import read_log

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]

BLOCKED_RUN = textwrap.dedent("""
    import importlib.abc, json, runpy, sys

    class Block(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split(".")[0] in ("sim", "numba"):
                raise ImportError(f"blocked in this test: {name}")
            return None

    sys.meta_path.insert(0, Block())
    sys.argv = ["flightsw"] + json.loads(sys.argv[1])
    try:
        runpy.run_module("flightsw", run_name="__main__")
    finally:
        loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("sim", "numba"))
        print("LOADED " + json.dumps(loaded), file=sys.stderr)
""")


def test_flightsw_run_flies_without_the_simulator_or_numba(tmp_path):
    from flightsw.schedule_cli import main as schedule_main

    sched = tmp_path / "schedule.npz"
    assert schedule_main(["build", "--config", "sitl", "--out", str(sched)]) == 0
    server = subprocess.Popen([sys.executable, "-m", "sim", "serve", "--port", "0",
                               "--lockstep", "--idle-exit", "20"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = server.stdout.readline()
        assert line.startswith("listening"), line
        port = line.split()[1].rsplit(":", 1)[1]
        out = tmp_path / "run"
        args = ["run", "--config", "sitl", "--port", port, "--schedule", str(sched),
                "--duration", "3", "--out", str(out)]
        r = subprocess.run([sys.executable, "-c", BLOCKED_RUN, json.dumps(args)], cwd=ROOT,
                           capture_output=True, text=True, timeout=300, check=False)
    finally:
        server.terminate()
        server.wait(timeout=10)
    loaded = [ln for ln in r.stderr.splitlines() if ln.startswith("LOADED ")]
    assert loaded and json.loads(loaded[-1][7:]) == [], r.stderr[-3000:]
    assert r.returncode == 0, r.stderr[-3000:]
    log = read_log(out)
    assert log.records.size == 300 and not log.truncated
    assert log.mode_names[int(log.records["mode"][-1])] == "mission"
