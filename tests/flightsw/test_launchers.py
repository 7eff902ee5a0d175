"""The launchers as a user meets them: flightsw sitl, flightsw run, sim serve, the dispatchers.

Each user error ends in one line naming the argument, key or file, exit code 2,
before anything is started; Ctrl-C and SIGTERM stop a flight cleanly with the
summary and the log written; the summary is strict JSON and each field means
one thing (docs/launchers.md).
"""

import json
import math
import os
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
    (GOOD + "telemetry_log_hz: -1\n", "telemetry_log_hz", "must be > 0"),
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


def test_run_port_only_for_sitl(tmp_path, capsys, nothing_starts, monkeypatch):
    monkeypatch.setattr(run_app, "_load_schedule", lambda a, cfg: (None, None))
    path = _flight_cfg(tmp_path, GOOD.replace("hal: sitl", "hal: hardware"))
    assert run_app.main(["--config", path, "--port", "14560"]) == 2
    assert "--port is for hal: sitl" in _one_line(capsys.readouterr().err)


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

    def with_a_diverged_figure(app, log):
        s = real(app, log)
        s["max_alt_error_m"] = math.inf  # as a diverged flight gives
        return s

    monkeypatch.setattr(sitl, "flight_summary", with_a_diverged_figure)
    out = tmp_path / "out"
    rc = sitl.main(["--duration", "3", "--out", str(out), "--no-plots", "--progress", "0.5"])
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
    assert s["sitl_mode"] == "lockstep" and "final_mode" in s
    stats = _strict((out / "executive_stats.json").read_text())
    assert stats["failsafe"] is False  # a normal end is not a fault
    with np.load(out / "flight_log.npz") as z:
        assert z["t"].size >= 0.9 * 3.0 * 20


def _sitl_process(out, *extra):
    return subprocess.Popen([PY, "-m", "flightsw", "sitl", "--out", str(out), "--no-plots",
                             "--progress", "1", *extra], stdout=subprocess.PIPE,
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


@SLOW
def test_simulator_that_does_not_start_is_one_line(tmp_path, capsys, monkeypatch):
    def spawn(a):
        return subprocess.Popen([PY, "-c", "import sys; print('sim: no tables', "
                                 "file=sys.stderr); sys.exit(2)"], stdout=subprocess.PIPE,
                                text=True)

    monkeypatch.setattr(sitl, "_spawn_server", spawn)
    assert sitl.main(["--duration", "2", "--out", str(tmp_path), "--no-plots"]) == 3
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert ("flightsw sitl: the simulator (python -m sim serve) exited with code 2 (its "
            "message is above)") in err.splitlines()


@pytest.fixture
def designed_schedule(monkeypatch):
    """flightsw run with the schedule designed (cached) here instead of a built file:
    the file's own checks are the schedule command's tests."""
    monkeypatch.setattr(run_app, "_load_schedule", lambda a, cfg: (None, None))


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
