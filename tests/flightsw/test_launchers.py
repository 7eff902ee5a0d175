"""The launchers as a user meets them: flightsw sitl, flightsw run, sim serve, the dispatchers.

Each user error ends in one line naming the argument, key or file, exit code 2,
before anything is started; Ctrl-C and SIGTERM stop a flight cleanly with the
summary and the log written; the summary is strict JSON and each field means
one thing (docs/launchers.md).
"""

import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from flightsw import app as run_app
from flightsw import cli, launch, sitl
from flightsw.flightlog.reader import read_log

REPO = Path(__file__).resolve().parents[2]
PY = sys.executable


def _strict(text):
    """json.loads that refuses Infinity and NaN (not JSON)."""
    def bad(c):
        raise ValueError(f"not JSON: {c}")

    return json.loads(text, parse_constant=bad)


def _one_line(err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def nothing_starts(monkeypatch):
    """Fail the test if the launchers get past validation."""
    def boom(*a, **k):
        raise AssertionError("started although the input was bad")

    monkeypatch.setattr(sitl, "_fly", boom)
    monkeypatch.setattr(run_app, "_run", boom)


# --------------------------------------------------------------------------- help


def _no_rest(text):
    for marker in ("``", ":mod:", ":class:", ":func:", "::\n"):
        assert marker not in text, marker


def test_flightsw_help_is_plain_text_naming_the_commands(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    _no_rest(out)
    for c in ("sitl", "run", "scenario", "log", "schedule"):
        assert f"\n  {c} " in out
    assert "python -m flightsw sitl --out out/sitl" in out
    assert "src-flightsw" in out and "src-sim" in out


def test_help_names_the_installed_script_when_started_as_it(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["/usr/local/bin/src-flightsw", "--help"])
    assert cli.main() == 0
    out = capsys.readouterr().out
    assert "src-flightsw sitl --out out/sitl" in out and "python -m flightsw" not in out.split(
        "Installed")[0]


@pytest.mark.parametrize("argv", [["sitl", "--help"], ["run", "--help"]])
def test_command_help_is_plain_text(argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 0
    out = capsys.readouterr().out
    _no_rest(out)
    assert out.startswith(f"usage: python -m flightsw {argv[0]}")
    assert "exit codes:" in out and "130" in out and "143" in out


def test_sim_help_is_plain_text():
    for argv in (["--help"], ["serve", "--help"]):
        p = subprocess.run([PY, "-m", "sim", *argv], capture_output=True, text=True, cwd=REPO,
                           timeout=60)
        assert p.returncode == 0, p.stderr
        _no_rest(p.stdout)
        assert "python -m sim serve" in p.stdout


@pytest.mark.parametrize("argv, usage", [
    (["schedule", "--help"], "usage: python -m flightsw schedule"),
    (["schedule", "build", "--help"], "usage: python -m flightsw schedule build"),
    (["log", "--help"], "usage: python -m flightsw log"),
])
def test_schedule_and_log_help_name_the_command_as_typed(argv, usage, capsys, monkeypatch):
    for argv0, cmd in (("-m", "python -m flightsw"), ("/usr/bin/src-flightsw", "src-flightsw")):
        monkeypatch.setattr(sys, "argv", [argv0])
        try:
            cli.main(argv)
        except SystemExit as e:
            assert e.code == 0
        out = capsys.readouterr().out
        assert out.startswith(usage.replace("python -m flightsw", cmd)), out


@pytest.mark.parametrize("argv, line", [
    (["schedule", "bogus"], "python -m flightsw schedule: argument {build,show,check}: invalid "
     "choice: 'bogus' (choose from 'build', 'show', 'check') (see python -m flightsw "
     "schedule --help)"),
    (["schedule", "show"], "python -m flightsw schedule show: the following arguments are "
     "required: FILE (see python -m flightsw schedule show --help)"),
    (["log"], "python -m flightsw log: the following arguments are required: path (see "
     "python -m flightsw log --help)"),
    (["log", "x.srclog", "--bogus"], "python -m flightsw log: unrecognized arguments: --bogus "
     "(see python -m flightsw log --help)"),
])
def test_schedule_and_log_argument_errors_are_one_line(argv, line, capsys):
    try:
        rc = cli.main(argv)
    except SystemExit as e:
        rc = e.code
    assert rc == 2
    assert _one_line(capsys.readouterr().err) == line


def test_schedule_and_log_errors_name_the_command(tmp_path, capsys):
    none = tmp_path / "none"
    assert cli.main(["log", str(none)]) == 2
    assert _one_line(capsys.readouterr().err) == f"flightsw log: {none}: no such file or directory"
    assert cli.main(["schedule", "show", str(none)]) == 2
    assert _one_line(capsys.readouterr().err).startswith(
        f"flightsw schedule: {none}: no such gain-schedule file; build it with: ")


def test_unknown_command_is_one_line(capsys):
    assert cli.main(["fly"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "unknown command 'fly'" in line and "sitl" in line


def test_choices_match_the_modules_they_stand_for():
    from flightsw.control.schedule import ARCHS
    from sim.model import TURBULENCE_STARTS
    from sim.serve import TURBULENCE_LEVELS as SERVE_LEVELS
    from sim.turbulence import LEVELS

    assert launch.TURBULENCE_LEVELS == LEVELS == SERVE_LEVELS
    assert set(launch.FLIGHT_ARCHS) <= set(ARCHS)
    assert TURBULENCE_STARTS == ("stationary", "rest")  # flightsw scenario's choices


# ---------------------------------------------------------------- bad arguments


@pytest.mark.parametrize("args, name, expected", [
    (["--duration", "nan"], "--duration", "finite number of seconds > 0"),
    (["--duration", "inf"], "--duration", "finite number of seconds > 0"),
    (["--duration", "0"], "--duration", "finite number of seconds > 0"),
    (["--duration", "-5"], "--duration", "finite number of seconds > 0"),
    (["--turbulence", "extreme"], "--turbulence", "choose from 'none', 'light'"),
    (["--speed", "0"], "--speed", "finite factor > 0"),
    (["--speed", "nan"], "--speed", "finite factor > 0"),
    (["--seed", "-1"], "--seed", "integer 0..4294967295"),
    (["--seed", "4294967296"], "--seed", "integer 0..4294967295"),
    (["--seed", "x"], "--seed", "integer 0..4294967295"),
    (["--rt-priority", "100"], "--rt-priority", "integer 0..99"),
])
def test_sitl_bad_argument_is_one_line_exit_2(args, name, expected, capsys, nothing_starts):
    with pytest.raises(SystemExit) as e:
        sitl.main(args)
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert f"argument {name}" in line and expected in line


@pytest.mark.parametrize("args, words", [
    (["--duration", "nan"], ["argument --duration", "finite number of seconds"]),
    (["--port", "0"], ["argument --port", "integer 1..65535"]),
])
def test_run_bad_argument_is_one_line_exit_2(args, words, capsys, nothing_starts):
    with pytest.raises(SystemExit) as e:
        run_app.main(["--config", "sitl", *args])
    assert e.value.code == 2
    line = _one_line(capsys.readouterr().err)
    assert all(w in line for w in words)


def test_sitl_bad_cpu_is_one_line(capsys, nothing_starts):
    assert sitl.main(["--cpu", "99"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--cpu 99" in line


# ------------------------------------------------------------------- bad configs


def _flight_cfg(tmp_path, text, name="flight.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


GOOD = "hal: sitl\nschedule:\n  alt_m: [4000, 5000, 6000]\n  mach: [0.40, 0.45, 0.50]\n"


@pytest.mark.parametrize("text, key, what", [
    (GOOD + "bogus: 1\n", "bogus", "unknown key"),
    (GOOD + "arch: thesis-magic\n", "arch", "must be one of"),
    (GOOD.replace("[0.40, 0.45, 0.50]", "[0.4, 2.0]"), "schedule.mach",
     "outside the flight envelope"),
    (GOOD.replace("[0.40, 0.45, 0.50]", "[0.5, 0.4]"), "schedule.mach", "must be increasing"),
    (GOOD + "telemetry_log_hz: 20\n", "telemetry_log_hz", "unknown key"),  # read by nothing
    (GOOD + "weights: nosuch\n", "sets.nosuch", "no such weight set"),
    (GOOD + "airframe: nosuch\n", "<file>", "no such airframe config"),
])
def test_bad_flight_config_key_is_named(tmp_path, text, key, what, capsys, nothing_starts):
    path = _flight_cfg(tmp_path, text)
    for main in (sitl.main, lambda a: run_app.main(a)):
        assert main(["--config", path]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"key '{key}'" in line and what in line


def test_binary_config_is_named_as_not_yaml(tmp_path, capsys, nothing_starts):
    p = tmp_path / "logo.png"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\xff\xfe" + bytes(range(256)))
    assert sitl.main(["--config", str(p)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(p) in line and "not a UTF-8 YAML file" in line
    assert run_app.main(["--config", str(p)]) == 2
    assert "not a UTF-8 YAML file" in _one_line(capsys.readouterr().err)
    assert sitl.main(["--mission", str(p)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(p) in line and "not a UTF-8 YAML file" in line
    airframe = _flight_cfg(tmp_path, GOOD + f"airframe: {p}\n")
    assert sitl.main(["--config", airframe]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(p) in line and "not a UTF-8 YAML file" in line


def test_missing_config_and_mission_are_named(tmp_path, capsys, nothing_starts):
    assert sitl.main(["--config", str(tmp_path / "none.yaml")]) == 2
    assert "none.yaml" in _one_line(capsys.readouterr().err)
    assert sitl.main(["--mission", "no_such_mission"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "no_such_mission" in line and "missions" in line


def test_unwritable_out_is_named(tmp_path, capsys, nothing_starts):
    f = tmp_path / "file"
    f.write_text("")
    assert sitl.main(["--out", str(f / "sub")]) == 2
    line = _one_line(capsys.readouterr().err)
    assert "--out" in line and "cannot create the folder" in line


def test_mach_2_hold_is_refused_before_flight(tmp_path, capsys, nothing_starts):
    text = (REPO / "config/missions/thesis_hold.yaml").read_text()
    assert "airspeed_m_s: 140.2" in text
    m = tmp_path / "mach2.yaml"
    m.write_text(text.replace("airspeed_m_s: 140.2", "airspeed_m_s: 641.0"))
    assert sitl.main(["--mission", str(m)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(m) in line and "legs[0] (hold)" in line
    assert "Mach 2.00" in line and "Mach 0.08..0.7" in line
    assert run_app.main(["--config", "sitl", "--mission", str(m)]) == 2
    assert "Mach 2.00" in _one_line(capsys.readouterr().err)


def test_run_without_a_built_schedule_says_how_to_build_it(tmp_path, capsys, nothing_starts):
    missing = tmp_path / "none.npz"
    assert run_app.main(["--config", "sitl", "--schedule", str(missing)]) == 2
    line = _one_line(capsys.readouterr().err)
    assert str(missing) in line and "python -m flightsw schedule build --config sitl" in line


def test_run_port_only_for_sitl(tmp_path, capsys, nothing_starts):
    path = _flight_cfg(tmp_path, GOOD.replace("hal: sitl", "hal: hardware"))
    assert run_app.main(["--config", path, "--port", "14560"]) == 2
    assert "--port is for hal: sitl" in _one_line(capsys.readouterr().err)


def test_run_on_hardware_refuses_duration(tmp_path, capsys, nothing_starts):
    path = _flight_cfg(tmp_path, GOOD.replace("hal: sitl", "hal: hardware"))
    assert run_app.main(["--config", path, "--duration", "60"]) == 2
    line = _one_line(capsys.readouterr().err)
    assert line == (f"flightsw run: --duration is not for hal: hardware ({path}): the onboard "
                    "flight software runs until stopped")


# ------------------------------------------- vehicle and flight-log configs first

VEHICLE_TYPOS = [
    ("stale_s: 0.025", "stale_ss: 0.025", "navgate.stale_ss", "unknown key"),
    ("nav_max_age_s: 0.1", "nav_max_agee_s: 0.1", "prearm.nav_max_agee_s", "unknown key"),
    ("min_height_m: 5.0", "min_hieght_m: 5.0", "commander.in_air.min_hieght_m", "unknown key"),
    ("max_unmet_fraction: 0.2", "max_unmet_fraction: 2.0", "health.max_unmet_fraction",
     "must be <= 1"),
]


@pytest.mark.parametrize("old, new, key, what", VEHICLE_TYPOS)
def test_vehicle_config_typo_is_named_before_anything_starts(tmp_path, capsys, monkeypatch,
                                                             nothing_starts, old, new, key,
                                                             what):
    text = (REPO / "config/vehicle.yaml").read_text()
    assert text.count(old) == 1, old
    broken = tmp_path / "vehicle.yaml"
    broken.write_text(text.replace(old, new))
    monkeypatch.setattr(launch, "VEHICLE_CONFIG", broken)
    for main in (sitl.main, run_app.main):
        assert main(["--config", "sitl", "--out", str(tmp_path / "out")]) == 2
        line = _one_line(capsys.readouterr().err)
        assert line.startswith(f"flightsw {'sitl' if main is sitl.main else 'run'}: {broken}: "
                               f"key '{key}': {what}"), line


def test_flightlog_config_is_checked_against_the_executive_rate(tmp_path, capsys, monkeypatch,
                                                                nothing_starts):
    # 100 Hz records drained at 10 Hz need two drain periods of ring: 20 records
    text = (REPO / "config/flightlog.yaml").read_text()
    assert "ring_capacity: 512" in text and "drain_rate_hz: 10.0" in text
    from flightsw.executive import load_executive_config

    assert load_executive_config().base_rate_hz == 100.0
    broken = tmp_path / "flightlog.yaml"
    broken.write_text(text.replace("ring_capacity: 512", "ring_capacity: 19"))
    monkeypatch.setattr(launch, "FLIGHTLOG_CONFIG", broken)
    for main in (sitl.main, run_app.main):
        assert main(["--config", "sitl", "--out", str(tmp_path / "out")]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"{broken}: key 'ring_capacity'" in line and "got 19" in line
    broken.write_text(text.replace("ring_capacity: 512", "ring_capacity: 20"))
    plan = sitl.Plan(sitl.build_parser().parse_args(["--out", str(tmp_path / "out")]))
    assert plan.flightlog_cfg.ring_capacity == 20


def test_flight_log_folder_is_the_flightlog_configs(tmp_path, monkeypatch):
    text = (REPO / "config/flightlog.yaml").read_text()
    assert "subdir: log " in text
    moved = tmp_path / "flightlog.yaml"
    moved.write_text(text.replace("subdir: log ", "subdir: records "))
    monkeypatch.setattr(launch, "FLIGHTLOG_CONFIG", moved)
    plan = sitl.Plan(sitl.build_parser().parse_args(["--out", str(tmp_path / "out")]))
    assert plan.log_dir == tmp_path / "out" / "records"


# -------------------------------------------------------------------- helpers


def test_clean_json_nulls_and_names_non_finite_values():
    data = {"a": math.inf, "b": [1.0, math.nan], "c": {"d": np.float64(-np.inf)}, "e": 2.5,
            "f": np.int64(3)}
    clean, bad = launch.clean_json(data)
    assert clean == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2.5, "f": 3}
    assert bad == ["a", "b[1]", "c.d"]
    _strict(launch.dumps(clean))
    with pytest.raises(ValueError):
        launch.dumps(data)


def test_progress_step_beats_during_a_long_step(capsys):
    p = launch.Progress("x", heartbeat_s=0.05)
    with p.step("waiting", "waited"):
        time.sleep(0.3)
    err = capsys.readouterr().err.splitlines()
    assert err[0] == "x: waiting..."
    assert sum(ln.startswith("x: still waiting (") for ln in err) >= 3
    assert err[-1].startswith("x: waited (0.")


def test_stop_signals():
    stopped = []
    old = signal.getsignal(signal.SIGTERM)
    with launch.StopSignals() as sig:
        with pytest.raises(launch.Interrupted) as e:
            os.kill(os.getpid(), signal.SIGINT)  # before attach: nothing flies yet
            time.sleep(1)
        assert e.value.signum == signal.SIGINT
    with launch.StopSignals() as sig:
        sig.attach(lambda: stopped.append(1))
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stopped == [1] and sig.name == "SIGTERM" and sig.exit_code == 143
        with pytest.raises(launch.Interrupted):  # a second signal does not wait
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)
    assert signal.getsignal(signal.SIGTERM) is old


@pytest.mark.parametrize("in_air, now, warned_at, want", [
    (False, 10.0, None, launch.STOP),   # on the ground or disarmed: the first signal stops
    (False, 10.0, 8.0, launch.STOP),
    (True, 10.0, None, launch.WARN),    # in the air: the first one only warns
    (True, 10.0, 7.0, launch.FORCE),    # a second within the 5 s window forces the stop
    (True, 10.0, 5.0, launch.FORCE),    # the window's end still counts
    (True, 10.0, 4.9, launch.WARN),     # too late: a new warning, a new window
])
def test_stop_decision(in_air, now, warned_at, want):
    assert launch.stop_decision(in_air, now, warned_at, 5.0) == want


def test_airborne_is_armed_and_in_the_air():
    from types import SimpleNamespace

    from flightsw.commander import InAirConfig
    from src_common.state import N_NAV, NAV_ALT, NAV_VT

    cfg = InAirConfig(min_airspeed_m_s=15.0, min_height_m=5.0, ground_altitude_m=100.0)

    def app(armed, vt, alt):
        nav = np.zeros(N_NAV)
        nav[NAV_VT], nav[NAV_ALT] = vt, alt
        return SimpleNamespace(commander=SimpleNamespace(armed=armed), nav=nav)

    assert launch.airborne(app(True, 140.0, 5000.0), cfg)
    assert launch.airborne(app(True, 20.0, 100.0), cfg)    # rolling faster than 15 m/s
    assert launch.airborne(app(True, 0.0, 106.0), cfg)     # 6 m above the ground
    assert not launch.airborne(app(True, 10.0, 104.0), cfg)  # on the ground: 4 m, 10 m/s
    assert not launch.airborne(app(False, 140.0, 5000.0), cfg)  # disarmed
    assert launch.airborne(app(True, math.nan, 104.0), cfg)  # unknown nav: in the air


def test_stop_signals_in_the_air_warn_then_force(capsys):
    now = [100.0]
    flying = [True]
    stopped = []
    said = []
    with launch.StopSignals(clock=lambda: now[0]) as sig:
        sig.attach(lambda: stopped.append(now[0]), in_air=lambda: flying[0], say=said.append,
                   window_s=5.0)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stopped == [] and sig.name is None  # still flying
        assert said == ["in the air: still flying; send the signal again within 5 s to force "
                        "the stop (outputs to failsafe)"]
        now[0] = 106.0  # after the window: warns again
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stopped == [] and len(said) == 2
        now[0] = 109.0  # within 5 s of that warning: forced
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert stopped == [109.0] and sig.name == "SIGINT" and sig.exit_code == 130
    with launch.StopSignals(clock=lambda: now[0]) as sig:
        flying[0] = False  # on the ground: the first signal stops
        sig.attach(lambda: stopped.append("ground"), in_air=lambda: flying[0], say=said.append)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.01)
        assert stopped[-1] == "ground" and sig.exit_code == 143 and len(said) == 2


def test_a_damaged_flight_log_is_an_error_not_an_empty_flight(tmp_path):
    from types import SimpleNamespace

    from flightsw.flightlog.writer import FlightLogWriter
    from flightsw.record import RECORD_DTYPE

    empty = tmp_path / "empty"
    FlightLogWriter(empty, RECORD_DTYPE).close()  # the arm was refused: nothing flew
    figures, log, error = launch.flight_summary(SimpleNamespace(), empty)
    assert error is None and log["t"].size == 0
    assert figures == {"duration_s": 0.0, "flight_figures": "no telemetry was logged"}
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "flight-0001.srclog").write_bytes(b"GIF89a" + bytes(200))
    figures, log, error = launch.flight_summary(SimpleNamespace(), bad)
    assert log is None and "not a flight log (bad magic)" in error
    assert figures == {"flight_figures": f"the flight log cannot be read: {error}"}


def test_flight_watch_stops_the_flight_when_the_simulator_exits(capsys):
    class Proc:
        def poll(self):
            return -9

    stops = []
    w = launch.FlightWatch(launch.Progress("x"), lambda: 12.5, 100.0, lambda: stops.append(1),
                           every_s=0.0, proc=Proc())
    with w:
        time.sleep(0.8)
    assert stops == [1] and w.sim_exit == -9
    assert "the simulator exited (code -9) during the flight; stopping" in \
        capsys.readouterr().err
    assert w.line(5.0) == "flying: t = 12.5 s of 100 s simulated, 2.5x real time"


# -------------------------------------------------------------------- sim serve


def _serve(*args):
    return subprocess.Popen([PY, "-m", "sim", "serve", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)


def test_sim_serve_reads_its_defaults_without_the_flight_software():
    code = ("import sys, sim.serve as s; s.build_parser(); d = s.load_server_defaults(); "
            "print([m for m in sys.modules if m.split('.')[0] == 'flightsw'], d.port)")
    p = subprocess.run([PY, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert p.returncode == 0, p.stderr
    from flightsw.hal.config import load_sitl_config

    cfg = load_sitl_config()
    assert p.stdout.split() == ["[]", str(cfg.port)]
    from sim.serve import load_server_defaults

    d = load_server_defaults()
    assert (d.mode, d.server_dt_s, d.server_speed, d.server_client_timeout_s) == (
        cfg.mode, cfg.server_dt_s, cfg.server_speed, cfg.server_client_timeout_s)


def test_sim_serve_port_in_use_is_one_line():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    try:
        p = _serve("--port", str(port))  # the real model: refused before it is built
        out, err = p.communicate(timeout=60)
    finally:
        s.close()
    assert p.returncode == 2 and out == ""
    line = _one_line(err)
    assert f"port {port} on 127.0.0.1 is in use" in line


@pytest.mark.parametrize("args, words", [
    (["--turbulence", "extreme"], ["--turbulence", "invalid choice"]),
    (["--dt", "nan"], ["--dt", "finite step"]),
    (["--speed", "-1"], ["--speed", "finite factor"]),
    (["--port", "70000"], ["--port", "0..65535"]),
])
def test_sim_serve_bad_arguments(args, words):
    p = _serve("--fake", *args)
    out, err = p.communicate(timeout=60)
    assert p.returncode == 2 and out == ""
    line = _one_line(err)
    assert all(w in line for w in words)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_sim_serve_stops_on_signal_without_traceback(sig):
    p = _serve("--fake", "--port", "0")
    assert p.stdout.readline().startswith("listening")
    p.send_signal(sig)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 0 and "Traceback" not in err
    assert "sim serve stats:" in err


# ------------------------------------------------------------------- flights

SLOW = pytest.mark.slow


def _all_values(obj, key):
    """Every occurrence of ``key`` anywhere in a nested summary."""
    found = []
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == key:
                found.append(v)
            found += _all_values(v, key)
    elif isinstance(obj, list):
        for v in obj:
            found += _all_values(v, key)
    return found


@SLOW
def test_short_lockstep_flight_summary(tmp_path, capfd, monkeypatch):
    real = sitl.flight_summary

    def with_a_diverged_figure(app, log_dir):
        figures, log, error = real(app, log_dir)
        figures["max_alt_error_m"] = math.inf  # as a diverged flight gives
        return figures, log, error

    monkeypatch.setattr(sitl, "flight_summary", with_a_diverged_figure)
    out = tmp_path / "out"
    rc = sitl.main(["--duration", "3", "--out", str(out), "--no-plots", "--progress", "0.5",
                    "--link-port", "0"])
    err = capfd.readouterr().err
    assert rc == 0, err
    for step in ("building the flight software", "warming up", "starting the simulator",
                 "connecting to the simulator", "flying 'thesis-default' for 3 s"):
        assert f"flightsw sitl: {step}" in err
    s = _strict((out / "summary.json").read_text())
    assert s["max_alt_error_m"] is None and s["nonfinite_fields"] == ["max_alt_error_m"]
    assert _all_values(s, "wall_time_s") == [s["wall_time_s"]]
    exe = s["executive"]
    assert exe["jitter_us"] is None and "lockstep" in exe["jitter_note"]
    assert 0 < exe["loop_wall_s"] < s["wall_time_s"]
    assert exe["sim_time_s"] == pytest.approx(3.0, abs=0.02) and exe["ticks"] == 300
    assert s["realtime_factor"] == pytest.approx(exe["sim_time_s"] / exe["loop_wall_s"])
    assert s["startup_wall_s"] + exe["loop_wall_s"] <= s["wall_time_s"]
    assert s["stopped_by"] is None and s["failsafe_during_flight"] is False
    assert s["sitl_mode"] == "lockstep" and s["final_mode"] == "mission"
    assert s["ended_in_air"] is True  # SITL ends the simulation in the air
    assert s["plots"] == "not drawn (--no-plots)"
    stats = _strict((out / "executive_stats.json").read_text())
    assert stats["failsafe"] is False  # a normal end is not a fault
    # the flight log is the record; beside it only what is made from it: the 3D
    # replay and the index page, the one file to open
    assert sorted(p.name for p in out.iterdir()) == ["executive_stats.json", "index.html", "log",
                                                     "replay.html", "replay.x3d",
                                                     "summary.json"]
    assert s["replay"] == {"html": "replay.html", "x3d": "replay.x3d"}
    assert f"open {out / 'index.html'}" in err
    links = re.findall(r'href="([^"]+)"', (out / "index.html").read_text())
    assert {"summary.json", "replay.html", "replay.x3d"} <= set(links)
    assert all((out / link).is_file() for link in links), links
    assert s["files"] == {"flight_log": "log/", "executive_stats": str(out /
                                                                       "executive_stats.json")}
    # duration_s: the HAL time the 300 records span, 299 periods of 10 ms, as the log
    # command has it
    from flightsw.flightlog.cli import main as log_main

    assert log_main([str(out), "--json"]) == 0
    listed = _strict(capfd.readouterr().out)
    assert listed["records"] == 300
    assert s["duration_s"] == pytest.approx(2.99, abs=1e-9) == listed["duration_s"]


def _sitl_process(out, *extra):
    return subprocess.Popen([PY, "-m", "flightsw", "sitl", "--out", str(out), "--no-plots",
                             "--progress", "1", "--link-port", "0", *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=REPO)


def _wait_flying(p, timeout=240.0):
    """Read stderr until the flight starts; returns the simulator's pid."""
    t_end = time.monotonic() + timeout
    pid = None
    lines = []
    while time.monotonic() < t_end:
        line = p.stderr.readline()
        if not line:
            break
        lines.append(line)
        if "simulator pid" in line:
            pid = int(line.split("simulator pid")[1].split()[0])
        if "flightsw sitl: flying '" in line:
            return pid
    raise AssertionError("the flight did not start:\n" + "".join(lines))


def _gone(pid, timeout=15.0):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.1)
    return False


@SLOW
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_flight_and_the_simulator(tmp_path, sig):
    out = tmp_path / "out"
    p = _sitl_process(out)
    try:
        sim_pid = _wait_flying(p)
        assert sim_pid is not None
        time.sleep(2.0)
        p.send_signal(sig)
        stdout, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + sig, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err
    assert _gone(sim_pid), "the simulator outlived the flight"
    s = _strict((out / "summary.json").read_text())
    assert s["stopped_by"] == signal.Signals(sig).name
    assert 1.0 < s["duration_s"] < 500.0  # stopped well before the mission's 587 s
    assert _strict(stdout) == s
    from flightsw.flightlog.reader import read_log

    log = read_log(out)
    assert log.records.shape[0] > 100 and not log.truncated


@SLOW
def test_simulator_dying_mid_flight_ends_the_flight(tmp_path):
    out = tmp_path / "out"
    p = _sitl_process(out)
    try:
        sim_pid = _wait_flying(p)
        time.sleep(1.0)
        os.kill(sim_pid, signal.SIGKILL)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 3, err
    assert "the simulator exited (code -9) during the flight; stopping" in err
    assert "Traceback" not in err
    s = _strict((out / "summary.json").read_text())
    assert s["stopped_by"] == "simulator exited" and s["simulator_exit_code"] == -9
    # the vehicle saw its nav go silent and took the nav gate's action first
    # (terminate in config/vehicle.yaml), reported with its cause
    fs = s["vehicle"]["failsafe"]
    assert fs["in_force"] == ["nav_lost"] and fs["action"] == "terminate"
    assert "simulator link lost" in fs["events"][0]
    assert s["final_mode"] == "terminate" and s["failsafe_during_flight"] is True
    r = read_log(out).records
    term = np.nonzero(r["mode"] == 3)[0]
    assert term.size and np.all(r["failsafe_flags"][term[0]:] & 2)


@SLOW
def test_simulator_that_does_not_start_is_one_line(tmp_path, capsys, monkeypatch):
    def spawn(a, *rest):
        return subprocess.Popen([PY, "-c", "import sys; print('sim: no tables', "
                                 "file=sys.stderr); sys.exit(2)"], stdout=subprocess.PIPE,
                                text=True)

    monkeypatch.setattr(sitl, "_spawn_server", spawn)
    assert sitl.main(["--duration", "2", "--out", str(tmp_path), "--no-plots",
                      "--link-port", "0"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert ("flightsw sitl: the simulator (python -m sim serve) exited with code 2 (its "
            "message is above)") in err.splitlines()


@pytest.fixture
def designed_schedule(monkeypatch):
    """flightsw run with the schedule designed (cached) here instead of a built file:
    the file's own checks are the schedule command's tests."""
    monkeypatch.setattr(run_app, "_load_schedule",
                        lambda a, airframe: (Path("designed in this test"), None))


@SLOW
def test_run_without_a_simulator_is_one_line(tmp_path, capsys, monkeypatch, designed_schedule):
    import dataclasses

    from flightsw.hal import config as hal_config

    real = hal_config.load_sitl_config
    monkeypatch.setattr(hal_config, "load_sitl_config",
                        lambda *a: dataclasses.replace(real(*a), connect_timeout_s=0.3))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]  # bound, never answering
    try:
        rc = run_app.main(["--config", "sitl", "--port", str(port), "--out", str(tmp_path)])
    finally:
        s.close()
    assert rc == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err
    last = err.splitlines()[-1]
    assert f"127.0.0.1:{port}" in last and f"python -m sim serve --port {port}" in last


@SLOW
def test_run_flies_for_its_duration_and_writes_summary_and_log(tmp_path, capsys,
                                                               designed_schedule):
    srv = _serve("--port", "0", "--lockstep", "--idle-exit", "30")
    try:
        port = int(srv.stdout.readline().split()[1].rsplit(":", 1)[1])
        out = tmp_path / "run"
        rc = run_app.main(["--config", "sitl", "--port", str(port), "--duration", "2",
                           "--out", str(out), "--progress", "0"])
    finally:
        srv.terminate()
        srv.communicate(timeout=30)
    assert rc == 0, capsys.readouterr().err
    s = _strict((out / "summary.json").read_text())
    assert s["binding"] == "sitl" and s["stopped_by"] is None
    assert s["executive"]["hal_time_s"] == pytest.approx(2.0, abs=0.02)
    assert s["executive"]["jitter_us"] is None
    from flightsw.flightlog.reader import read_log

    assert read_log(out).records.shape[0] == s["executive"]["ticks"]


@SLOW
def test_run_onboard_first_signal_in_the_air_flies_on_the_second_forces(
        tmp_path, capsys, monkeypatch, designed_schedule):
    """The onboard binding's stop, end to end: flown on SITL as if it were the hardware."""
    import threading

    from flightsw.vehicle import FlightApp

    monkeypatch.setattr(run_app, "ONBOARD_BINDINGS", ("hardware", "sitl"))
    apps = []
    real_engage = FlightApp.engage

    def engage(self):
        apps.append(self)
        return real_engage(self)

    monkeypatch.setattr(FlightApp, "engage", engage)
    sent = []

    def pilot():
        def wait_hal_time(t, timeout=120.0):
            t_end = time.monotonic() + timeout
            while time.monotonic() < t_end:
                if apps and apps[0].hal.time_s() > t:
                    return apps[0].hal.time_s()
                time.sleep(0.002)
            raise AssertionError(f"HAL time {t} s not reached")

        sent.append(wait_hal_time(1.0))
        os.kill(os.getpid(), signal.SIGINT)  # in the air: warns, flies on
        sent.append(wait_hal_time(sent[0] + 2.0))
        os.kill(os.getpid(), signal.SIGINT)  # within the window: forced

    srv = _serve("--port", "0", "--lockstep", "--idle-exit", "30")
    try:
        port = int(srv.stdout.readline().split()[1].rsplit(":", 1)[1])
        out = tmp_path / "run"
        th = threading.Thread(target=pilot, daemon=True)
        th.start()
        rc = run_app.main(["--config", "sitl", "--port", str(port), "--out", str(out),
                           "--progress", "0"])
        th.join(timeout=10)
    finally:
        srv.terminate()
        srv.communicate(timeout=30)
    err = capsys.readouterr().err
    assert rc == 130, err
    assert err.count("flightsw run: in the air: still flying; send the signal again within "
                     f"{launch.FORCE_STOP_WINDOW_S:g} s to force the stop (outputs to "
                     "failsafe)") == 1
    assert "Traceback" not in err
    s = _strict((out / "summary.json").read_text())
    assert s["stopped_by"] == "SIGINT" and s["ended_in_air"] is True
    assert s["final_mode"] == "mission"
    from flightsw.flightlog.reader import read_log

    r = read_log(out).records
    # flown on, armed, after the first signal, until the second one
    after = r["t"] > sent[0] + 0.5
    assert r["t"][-1] >= sent[1] - 0.02 and np.all(r["armed"][after] == 1)
