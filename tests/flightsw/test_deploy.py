"""The onboard install: the wheel of deploy/build_onboard.py installed into a fresh venv
flies ``flightsw run`` from the built schedule on the SITL binding, the simulator in a
process of its own and not installed in the flight software's.

How the venv is made, and why. A venv with numpy, scipy, pymavlink and pyyaml
installed from the network takes minutes and needs the network, too slow for
CI. So the fresh venv (``python -m venv --without-pip``) gets its third-party
packages from this test's own environment by a ``.pth`` file whose one line is
the outer venv's site-packages folder. Lines of a ``.pth`` file are plain path
entries: that folder is put on ``sys.path`` but is not a site directory, so
the ``.pth`` files inside it are not run, and among them is the editable
install's finder of ``src-flight`` (``__editable__.src_flight-0.1.0.pth``),
the only thing that would make ``sim``, ``flightsw`` or ``gcs_tools`` of the
checkout importable. The onboard wheel is then installed with ``pip install
--no-deps --no-index`` (the outer pip, ``--python`` the venv's interpreter),
and the flight software runs with its working directory outside the
checkout. The test checks that ``sim`` cannot be found in the venv (really
not installed there, not blocked) and that ``flightsw`` is the wheel's copy.
numba, matplotlib and python-control are in the outer environment, so the
flight process blocks them (an ImportError as if absent): the onboard wheel
does not require them, and the flight must not need them.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "deploy"))
import build_onboard  # noqa: E402

#: what a process prints of the venv: where flightsw is, and whether sim can be found
PROBE = ("import importlib.util, json, flightsw, numpy; print(json.dumps({'flightsw': "
         "flightsw.__file__, 'sim': importlib.util.find_spec('sim') is not None, "
         "'gcs_tools': importlib.util.find_spec('gcs_tools') is not None}))")

RUN = textwrap.dedent("""
    import importlib.abc, json, runpy, sys

    NOT_ONBOARD = ("numba", "matplotlib", "control")

    class Absent(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name.split(".")[0] in NOT_ONBOARD:
                raise ImportError(f"not in the onboard install: {name}")
            return None

    sys.meta_path.insert(0, Absent())
    sys.argv = ["src-flightsw"] + json.loads(sys.argv[1])
    try:
        runpy.run_module("flightsw", run_name="__main__")
    finally:
        loaded = sorted({m.split(".")[0] for m in sys.modules}
                        & {"sim", "gcs_tools", *NOT_ONBOARD})
        print("LOADED " + json.dumps(loaded), file=sys.stderr)
""")


def _sitl_schedule() -> Path:
    """The schedule of config/flight/sitl.yaml, from the design cache (designed on a miss)."""
    from flightsw.control.artifact import executive_dt, flight_schedule_spec, schedule_cache_file
    from src_common.config import load_airframe

    spec = flight_schedule_spec("sitl")
    return schedule_cache_file(load_airframe(spec.airframe), spec.arch, spec.weights,
                               spec.alts, spec.machs, executive_dt(), spec.actuators)


def _venv(tmp: Path, wheel: Path) -> Path:
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True,
                   timeout=120)
    py = venv / "bin" / "python"
    inner = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                            "['purelib'])"], capture_output=True, text=True, check=True)
    outer = sysconfig.get_paths()["purelib"]
    Path(inner.stdout.strip(), "outer-deps.pth").write_text(outer + "\n")
    r = subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install",
                        "--no-deps", "--no-index", "--disable-pip-version-check", "-q",
                        str(wheel)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    return venv


def test_the_onboard_wheel_installs_and_flies_without_the_simulator(tmp_path):
    # the simulator starts (its model and numba kernels load) while the wheel is built
    # and installed: an "aircraft" of its own process and environment
    server = subprocess.Popen([sys.executable, "-m", "sim", "serve", "--port", "0",
                               "--lockstep", "--idle-exit", "60"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        _install_and_fly(tmp_path, server)
    finally:
        server.terminate()
        server.wait(timeout=10)


def _install_and_fly(tmp_path: Path, server: subprocess.Popen) -> None:
    sched = _sitl_schedule()
    wheel = build_onboard.build("sitl", sched, tmp_path / "dist")
    assert wheel.name == "src_flight_onboard-0.1.0-py3-none-any.whl"
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        meta = z.read("src_flight_onboard-0.1.0.dist-info/METADATA").decode()
    # what the aircraft needs, and nothing of the simulator, its tables or the figures
    assert {"flightsw/app.py", "flightsw/data/schedule.npz", "flightsw/data/lift_table.npz",
            "src_common/config/flight/sitl.yaml", "src_common/config/hal/hardware.yaml",
            "src_common/config/vehicle.yaml"} <= names
    assert not [n for n in names if n.startswith(("sim/", "gcs_tools/"))]
    assert not [n for n in names if n.endswith("aero_tables.npz")]
    assert "flightsw/plots.py" not in names and "flightsw/sitl.py" not in names
    reqs = [ln.split(": ", 1)[1] for ln in meta.splitlines() if ln.startswith("Requires-Dist")]
    assert not [r for r in reqs if r.startswith(("numba", "matplotlib", "control"))
                and "extra ==" not in r]
    assert 'numba>=0.58; extra == "fast"' in reqs

    venv = _venv(tmp_path, wheel)
    py = venv / "bin" / "python"
    work = tmp_path / "aircraft"  # outside the checkout: nothing of it on sys.path
    work.mkdir()
    # nor through a developer's PYTHONPATH (a work tree of the checkout on it)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    probe = subprocess.run([str(py), "-c", PROBE], cwd=work, capture_output=True, text=True,
                           check=True, env=env)
    seen = json.loads(probe.stdout)
    assert seen == {"flightsw": seen["flightsw"], "sim": False, "gcs_tools": False}
    assert Path(seen["flightsw"]).is_relative_to(venv)
    assert (venv / "bin" / "src-flightsw").is_file()
    # the preflight of the installed set: the schedule it carries loads fresh (the
    # simulator's inputs named as not present), the envelope check's lift table is the
    # extract cut from the tables the schedule was designed on
    pre = subprocess.run([str(venv / "bin" / "src-flightsw"), "preflight", "--config", "sitl",
                          "--no-link"], cwd=work, capture_output=True, text=True, timeout=120,
                         env=env)
    items = {ln.split()[1]: ln for ln in pre.stdout.splitlines() if ln[:4] in ("PASS", "FAIL")}
    assert pre.returncode == 0 and list(items) == ["config", "schedule", "schedule_stable",
                                                   "lift_table"], pre.stdout + pre.stderr
    assert "not present here: aero_tables, code:sim" in items["schedule"]
    assert "flightsw/data/lift_table.npz: the schedule's aero tables" in items["lift_table"]

    line = server.stdout.readline()
    assert line.startswith("listening"), line
    port = line.split()[1].rsplit(":", 1)[1]
    out = work / "run"
    t0 = time.monotonic()
    r = subprocess.run([str(py), "-c", RUN, json.dumps(
        ["run", "--config", "sitl", "--port", port, "--duration", "3", "--out", str(out)])],
        cwd=work, capture_output=True, text=True, timeout=300, check=False, env=env)
    wall = time.monotonic() - t0
    loaded = [ln for ln in r.stderr.splitlines() if ln.startswith("LOADED ")]
    assert loaded and json.loads(loaded[-1][7:]) == [], r.stderr[-3000:]
    assert r.returncode == 0, r.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    # the schedule the wheel carries, loaded from the venv (no --schedule was given)
    assert Path(summary["schedule_file"]).is_relative_to(venv)
    assert summary["final_mode"] == "mission" and summary["arm_refused"] is None
    # the flight log reads back in the outer environment: 3 s of 100 Hz ticks
    from flightsw.flightlog import read_log

    log = read_log(out)
    assert log.records.size == 300 and not log.truncated
    assert wall < 120


def test_the_systemd_unit_starts_the_onboard_profile_and_restarts_on_failure():
    """deploy/src-flightsw.service: the dry run, then the flight on the onboard profile
    (both command lines accepted by flightsw run's parser); restarted on failure but
    not after a config error (exit 2); a stop by SIGTERM or SIGINT is a success."""
    import configparser
    import shlex
    import signal

    from flightsw import app
    from flightsw.launch import EXIT_USAGE

    unit = configparser.ConfigParser(interpolation=None, strict=True)
    unit.optionxform = str
    unit.read(ROOT / "deploy" / "src-flightsw.service")
    svc = unit["Service"]
    # one main process (RestartPreventExitStatus applies to it, not to an
    # ExecStartPre): the dry run, and only when it passed the flight, exec'd
    assert "ExecStartPre" not in svc
    sh, dash_c, script = shlex.split(svc["ExecStart"])
    assert (sh, dash_c) == ("/bin/sh", "-c")
    first, then = script.split(" && exec ")
    pre, start = shlex.split(first), shlex.split(then)
    assert Path(start[0]).name == "src-flightsw" and start[1] == "run"
    assert pre == start + ["--dry-run"]
    a = app.build_parser().parse_args(start[2:])
    assert a.config == "/etc/src-flightsw/onboard.yaml" and a.out is None  # onboard.log_dir
    assert a.arm == "ground"  # standby until the ground station arms
    assert app.build_parser().parse_args(pre[2:]).dry_run
    assert svc["Restart"] == "on-failure" and 0 < float(svc["RestartSec"]) <= 10
    assert svc["RestartPreventExitStatus"].split() == [str(EXIT_USAGE)]
    assert set(svc["SuccessExitStatus"].split()) == {str(128 + signal.SIGINT),
                                                     str(128 + signal.SIGTERM)}
    assert int(unit["Unit"]["StartLimitBurst"]) >= 3
    # the profile's log folder is the unit's state directory
    onboard = yaml_load(ROOT / "config" / "flight" / "onboard.yaml")["onboard"]
    assert onboard["log_dir"] == "/var/lib/" + svc["StateDirectory"] == svc["WorkingDirectory"]
    assert unit["Install"]["WantedBy"] == "multi-user.target"
    env = dict(kv.split("=", 1) for kv in shlex.split(svc["Environment"]))
    assert env["NUMBA_CACHE_DIR"].startswith("/var/cache/" + svc["CacheDirectory"] + "/")


def yaml_load(path: Path) -> dict:
    import yaml

    return yaml.safe_load(path.read_text())


class _ArmingStation:
    """A ground station on 127.0.0.1 (pymavlink): ``ARM_AFTER_S`` after the vehicle's
    first HEARTBEAT it sends COMMAND_LONG COMPONENT_ARM_DISARM (arm) to where it came
    from, and keeps the HEARTBEATs and COMMAND_ACKs it hears."""

    #: at once: the SITL aircraft starts in the air, and in standby (outputs at failsafe)
    #: this pitch-unstable airframe departs within a second
    ARM_AFTER_S = 0.0

    def __init__(self):
        import socket
        import threading

        from pymavlink.dialects.v20 import common as mavlink2

        self.M = mavlink2
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.heartbeats, self.acks, self.texts = [], [], []
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, daemon=True)
        self._th.start()

    def _loop(self):
        M = self.M
        rx, tx = M.MAVLink(None), M.MAVLink(None, srcSystem=255, srcComponent=190)
        arm_at = vehicle = None
        while not self._stop.is_set():
            if arm_at is not None and time.monotonic() >= arm_at:
                arm_at = None
                self.sock.sendto(tx.command_long_encode(
                    1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(tx),
                    vehicle)
            try:
                data, addr = self.sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            for m in rx.parse_buffer(data) or []:
                if m.get_type() == "HEARTBEAT":
                    self.heartbeats.append((m.get_srcSystem(), m.get_srcComponent(), m.type))
                    if vehicle is None:
                        vehicle, arm_at = addr, time.monotonic() + self.ARM_AFTER_S
                        self.sock.sendto(tx.heartbeat_encode(M.MAV_TYPE_GCS,
                                                             M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                             0).pack(tx), addr)
                elif m.get_type() == "COMMAND_ACK":
                    self.acks.append((m.command, m.result))
                elif m.get_type() == "STATUSTEXT":
                    self.texts.append(m.text)

    def close(self):
        self._stop.set()
        self._th.join()
        self.sock.close()


def test_the_onboard_profile_flies_with_its_log_folder_and_ground_link(tmp_path):
    """A profile on the SITL binding (real time), as the service starts it: no --out (the
    flight goes to onboard.log_dir, taken from the config's folder), ``--arm ground``:
    standby until a ground station on 127.0.0.1 (pymavlink), sent to as onboard.link
    says, hears the vehicle's HEARTBEAT and arms it over the link; then the mission."""
    import yaml
    from pymavlink.dialects.v20 import common as mavlink2

    from flightsw import app
    from flightsw.flightlog import read_log

    gcs = _ArmingStation()
    fc = yaml.safe_load((ROOT / "config" / "flight" / "sitl.yaml").read_text())
    fc["schedule_file"] = str(_sitl_schedule())
    fc["onboard"] = {"log_dir": "flights", "link": {
        "bind_port": 0, "gcs": [f"127.0.0.1:{gcs.port}"]}}
    path = tmp_path / "profile.yaml"
    path.write_text(yaml.safe_dump(fc))
    server = subprocess.Popen([sys.executable, "-m", "sim", "serve", "--port", "0",
                               "--realtime", "--idle-exit", "20"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        line = server.stdout.readline()
        assert line.startswith("listening"), line
        port = line.split()[1].rsplit(":", 1)[1]
        rc = app.main(["--config", str(path), "--port", port, "--duration", "3",
                       "--progress", "0", "--arm", "ground"])
    finally:
        server.terminate()
        server.wait(timeout=10)
        gcs.close()
    assert rc == 0
    out = tmp_path / "flights"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["link"]["tx_msgs"] > 0 and summary["arm_refused"] is None
    # the vehicle: system 1, the autopilot, a fixed wing (flightsw/link/identity.py)
    assert gcs.heartbeats and set(gcs.heartbeats) == {(1, 1, mavlink2.MAV_TYPE_FIXED_WING)}
    assert (mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, mavlink2.MAV_RESULT_ACCEPTED) in gcs.acks, \
        gcs.texts
    # armed by that command (nothing else arms with --arm ground), then the mission
    assert summary["link"]["cmd_accepted"] == 1
    assert summary["vehicle"]["commander"]["transitions"][0].endswith(
        "standby -> mission (armed: mission)")
    assert summary["final_mode"] == "mission"
    assert read_log(out).records.size > 200  # 3 s at 100 Hz, less the start's
