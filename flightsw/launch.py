"""What the launchers (``flightsw sitl``, ``flightsw run``) share: how a user meets them.

- argument types that say what was expected (:func:`seconds`, :func:`speed`,
  :func:`seed`), and a parser whose errors are one line (:class:`Parser`);
- the flight config read and checked before anything starts
  (:func:`load_flight_config`), a binary file named as such;
- progress lines on stderr, with a heartbeat for a long step
  (:class:`Progress`);
- SIGINT and SIGTERM turned into a clean stop of the executive
  (:class:`StopSignals`), and on the onboard binding a first signal in the
  air that does not stop (:func:`stop_decision`, :func:`airborne`);
- what both launchers check before anything starts (:class:`FlightPlan`),
  how every flight ends (:func:`close_flight`), and the summary fields they
  share (:func:`flight_summary`, :func:`launcher_fields`,
  :func:`finish_summary`, :func:`exit_status`);
- JSON without Infinity or NaN (:func:`clean_json`).

Exit codes (``docs/launchers.md``): :data:`EXIT_OK`, :data:`EXIT_FLIGHT`,
:data:`EXIT_USAGE`, :data:`EXIT_UNAVAILABLE`, and 128 + the signal number
after a stop by signal (130 for Ctrl-C, 143 for SIGTERM).

This is launcher code: it reads the wall clock and prints; the flight
software core does neither.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from src_common.config import ConfigError, Section, load_yaml, resolve_config

EXIT_OK = 0
EXIT_FLIGHT = 1  # a failsafe during the flight, the arm refused, or the flight log unreadable
EXIT_USAGE = 2  # bad argument, config or mission: nothing was started
EXIT_UNAVAILABLE = 3  # the simulator or the hardware could not be started or reached

#: turbulence levels of the simulator (sim/turbulence.py LEVELS; a test keeps them equal)
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
#: what summary.json's ``executive.jitter_us`` is, by lockstep (True) or not
JITTER_NOTES = {
    True: "lockstep: a tick starts when the simulator has stepped, on simulated time; there "
          "is no wall-clock deadline to be late for, so no jitter (null)",
    False: "lateness of each tick's start behind its wall-clock deadline: p50, p99, max in us",
}
#: wall seconds within which a second stop signal forces the stop of a flight in the air on
#: the onboard binding (the first one only warns; docs/launchers.md, "Stopping")
FORCE_STOP_WINDOW_S = 5.0
#: config/vehicle.yaml, or a copy (None: the loaders' default, config/vehicle.yaml)
VEHICLE_CONFIG: Path | None = None
#: config/flightlog.yaml, or a copy
FLIGHTLOG_CONFIG: str | Path = "flightlog"
#: architectures the flight application flies (flightsw/vehicle.py)
FLIGHT_ARCHS = ("lq-alloc", "thesis-pinv")
#: keys of a flight config (config/flight/*.yaml) and what each holds
FLIGHT_KEYS = {
    "hal": "binding: sitl | hardware",
    "mission": "mission name or file",
    "airframe": "airframe name or file",
    "arch": "control architecture",
    "actuators": "actuator model of the design: realistic | instant",
    "weights": "LQ weight set (config/control/lq.yaml sets)",
    "schedule": "gain-schedule grid: alt_m, mach",
    "schedule_file": "the built gain schedule (python -m flightsw schedule build)",
    "notes": "free text",
    "onboard": "the onboard profile: hal_config, log_dir, link, preflight (docs/deploy.md)",
}


class UsageError(Exception):
    """A user error: one line, exit :data:`EXIT_USAGE`."""


class Unavailable(Exception):
    """The simulator or the hardware is not there: one line, exit :data:`EXIT_UNAVAILABLE`."""


class Interrupted(BaseException):
    """A stop signal arrived before the flight started (or a second one during it)."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def command_name() -> str:
    """How the user started us: ``src-flightsw`` (installed script) or ``python -m flightsw``."""
    base = os.path.basename(sys.argv[0]) if sys.argv and sys.argv[0] else ""
    return "src-flightsw" if base.startswith("src-flightsw") else "python -m flightsw"


# --------------------------------------------------------------------- arguments


class Parser(argparse.ArgumentParser):
    """argparse with plain-text help kept as written and one-line errors."""

    def __init__(self, *args: Any, **kwargs: Any):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_USAGE, f"{self.prog}: {message} (see {self.prog} --help)\n")


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def seconds(text: str) -> float:
    """A finite duration > 0, in seconds."""
    v = _number(text)
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return v


def speed(text: str) -> float:
    """A finite factor > 0 (simulated seconds per wall second)."""
    v = _number(text)
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite factor > 0, got {text!r}")
    return v


def int_range(lo: int, hi: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer {lo}..{hi}, "
                                             f"got {text!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected an integer {lo}..{hi}, got {text!r}")
        return v

    return parse


def seed(text: str) -> int:
    """A turbulence seed: an integer 0 .. 2**32 - 1 (it travels as 32 bits)."""
    return int_range(0, 0xFFFFFFFF)(text)


def out_dir(path: str, what: str = "--out", create: bool = True) -> Path:
    """Create the output folder now, so a bad path fails before anything starts.

    ``create=False`` (a dry run, which writes nothing): only check that the folder
    exists and is writable, or that its nearest existing parent would let it be made.
    """
    p = Path(path)
    if not create:
        q = p
        while not q.exists() and q != q.parent:
            q = q.parent
        if not q.is_dir():
            raise UsageError(f"{what} {path}: {q} is not a folder")
        if not os.access(q, os.W_OK):
            raise UsageError(f"{what} {path}: folder {q} is not writable")
        return p
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{what} {path}: cannot create the folder ({exc.strerror})") from None
    if not os.access(p, os.W_OK):
        raise UsageError(f"{what} {path}: folder is not writable")
    return p


# ------------------------------------------------------------------------ config


def read_yaml(path: str | Path) -> dict[str, Any]:
    """:func:`src_common.config.load_yaml`, with a binary or non-UTF-8 file named as such."""
    try:
        return load_yaml(path)
    except UnicodeDecodeError:
        raise ConfigError(path, "<file>", "not a UTF-8 YAML file") from None


def _numbers(sec: Section, key: str) -> list[float]:
    val = sec.data.get(key)
    if (not isinstance(val, list) or not val
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       and math.isfinite(v) for v in val)):
        raise ConfigError(sec.path, sec._key(key), f"expected a non-empty list of finite "
                          f"numbers, got {val!r}")
    if any(b <= a for a, b in zip(val, val[1:], strict=False)):
        raise ConfigError(sec.path, sec._key(key), f"must be increasing, got {val!r}")
    return [float(v) for v in val]


def load_flight_config(name_or_path: str, envelope: Any = None) -> Section:
    """Read and check a flight config (``config/flight/NAME.yaml`` or a file).

    Checks every key the flight application reads (unknown keys are refused,
    with the known ones listed), so that nothing is built or started on a
    config that would fail later. ``envelope`` (``mission_check.Envelope``)
    bounds the gain-schedule grid.

    Raises
    ------
    ConfigError
        Names the file and the key.
    """
    path = resolve_config(name_or_path, "flight")
    cfg = Section(read_yaml(path), path)
    for k in cfg.data:
        if k not in FLIGHT_KEYS:
            raise ConfigError(path, str(k), f"unknown key; expected one of {tuple(FLIGHT_KEYS)}")
    cfg.str("hal", "sitl", choices=("sitl", "hardware"))
    cfg.str("mission", "default")
    cfg.str("airframe", "default")
    cfg.str("arch", "lq-alloc", choices=FLIGHT_ARCHS)
    cfg.str("actuators", "realistic", choices=("realistic", "instant"))
    cfg.str("weights", "ours")
    sch = cfg.section("schedule", required=False)
    for k in sch.data:
        if k not in ("alt_m", "mach"):
            raise ConfigError(path, sch._key(str(k)), "unknown key; expected alt_m or mach")
    if envelope is None:
        envelope_ranges = {}
    else:
        envelope_ranges = {
            "alt_m": (envelope.altitude_min_m, envelope.altitude_max_m,
                      f"{envelope.altitude_min_m:g}..{envelope.altitude_max_m:g} m"),
            "mach": (envelope.mach_min, envelope.mach_max,
                     f"Mach {envelope.mach_min:g}..{envelope.mach_max:g}")}
    for key in ("alt_m", "mach"):
        if not sch.has(key):
            continue
        grid = _numbers(sch, key)
        if key in envelope_ranges:
            lo, hi, shown = envelope_ranges[key]
            if grid[0] < lo or grid[-1] > hi:
                raise ConfigError(path, sch._key(key), f"outside the flight envelope {shown}")
    return cfg


def check_flight_inputs(cfg: Section, mission: str | None) -> tuple[Any, Any]:
    """Airframe, weight set and mission of a flight config, the mission against the envelope.

    Returns ``(airframe, mission)``. Everything is read and checked; nothing
    is built.
    """
    from flightsw.control.weights import load_weights
    from flightsw.guidance import load_mission
    from flightsw.mission_check import require_in_envelope
    from src_common.config import load_airframe

    airframe = cfg.str("airframe", "default")
    mission = mission or cfg.str("mission", "default")
    # read each file once here first: a binary file is named as such, not as
    # a codec error from deep inside a loader
    read_yaml(resolve_config(airframe, "airframe"))
    read_yaml(resolve_config(mission, "missions"))
    af = load_airframe(airframe)
    load_weights(cfg.str("weights", "ours"))
    m = load_mission(mission)
    require_in_envelope(m, af)
    return af, m


# ------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class VehicleConfigs:
    """The sections of ``config/vehicle.yaml`` the flight application reads, checked."""

    commander: Any
    prearm: Any
    navgate: Any
    health: Any


def load_vehicle_configs(path: str | Path | None = None) -> VehicleConfigs:
    """Every section of ``config/vehicle.yaml`` (or ``path``) the vehicle reads, checked now.

    Raises
    ------
    ConfigError
        Names the file and the key.
    """
    from flightsw.commander import load_commander_config
    from flightsw.health import load_health_config
    from flightsw.navgate import load_navgate_config
    from flightsw.prearm import load_prearm_config

    return VehicleConfigs(load_commander_config(path), load_prearm_config(path),
                          load_navgate_config(path), load_health_config(path))


class FlightPlan:
    """Everything both launchers check before anything starts (docs/launchers.md).

    In this order: the launcher's own arguments (:meth:`check_arguments`),
    the flight config (the gain-schedule grid inside the envelope), the
    arguments that depend on its binding (:meth:`check_binding`), the
    airframe, weight set and mission (against the envelope), every section
    of ``config/vehicle.yaml`` the vehicle reads, the executive config,
    ``config/flightlog.yaml`` (its ring against the executive's base rate),
    the HAL config (:meth:`load_hal_config`), the ``--out`` folder (created)
    and the ``--stats-json`` folder. A subclass adds what only its launcher
    needs after that.

    Raises
    ------
    UsageError, ConfigError
        One line naming the argument, or the file and the key.
    """

    create_out = True  # False: check the --out folder, do not make it (a dry run)

    def __init__(self, a: Any):
        from flightsw.commander import default_vehicle_config
        from flightsw.executive import load_executive_config
        from flightsw.flightlog.config import load_flightlog_config
        from flightsw.navgate import load_envelope

        if not (a.progress >= 0 and a.progress < math.inf):
            raise UsageError(f"--progress {a.progress}: expected a finite number of "
                             "seconds >= 0")
        self.check_arguments(a)
        read_yaml(VEHICLE_CONFIG or default_vehicle_config())  # a binary file named as such
        envelope = load_envelope(VEHICLE_CONFIG)
        self.cfg = load_flight_config(a.config, envelope)
        self.binding = self.cfg.str("hal", "sitl", choices=("sitl", "hardware"))
        self.check_binding(a)
        self.airframe, self.mission = check_flight_inputs(self.cfg, a.mission)
        self.mission_arg = a.mission
        self.vehicle = load_vehicle_configs(VEHICLE_CONFIG)
        self.exe_cfg = load_executive_config()
        self.flightlog_cfg = load_flightlog_config(
            FLIGHTLOG_CONFIG, control_rate_hz=self.exe_cfg.base_rate_hz)
        self.hal_cfg = self.load_hal_config()
        self.out = out_dir(a.out, create=self.create_out)
        self.log_dir = self.out / self.flightlog_cfg.subdir
        self.stats_path = Path(a.stats_json) if a.stats_json else \
            self.out / "executive_stats.json"
        if a.stats_json and not self.stats_path.parent.is_dir():
            raise UsageError(f"--stats-json {a.stats_json}: no such folder "
                             f"{self.stats_path.parent}")

    def check_arguments(self, a: Any) -> None:
        """The launcher's own argument checks that need no config."""

    def check_binding(self, a: Any) -> None:
        """The argument checks that depend on the flight config's ``hal:`` binding."""

    def load_hal_config(self) -> Any:
        """The HAL config the flight will open."""
        raise NotImplementedError


# ------------------------------------------------------------------ the flight


def launcher_main(name: str, build_parser: Callable[[], Parser], plan: Callable[[Any], Any],
                  fly: Callable[[Any, Any, Progress, float], int],
                  argv: list[str] | None) -> int:
    """A launcher's entry point: the arguments, then ``plan(args)`` (every check; a
    user error is one line and :data:`EXIT_USAGE`), then ``fly(args, plan, progress,
    wall0)``; returns the exit status."""
    wall0 = time.monotonic()
    a = build_parser().parse_args(argv)
    progress = Progress(name)
    try:
        checked = plan(a)
    except (ConfigError, UsageError) as exc:
        print(f"{name}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return fly(a, checked, progress, wall0)


def start_error(exc: BaseException, flying: bool, hal_hint: str = "") -> tuple[int, str] | None:
    """Exit code and line for what ended a launcher before or during the flight.

    A stop signal before the flight started: 128 + the signal; during it (a
    second signal), None: the summary is still written. A config error:
    :data:`EXIT_USAGE`. The simulator or the hardware (:class:`Unavailable`,
    a :class:`~flightsw.hal.base.HalError`, ``hal_hint`` after it):
    :data:`EXIT_UNAVAILABLE`.
    """
    if isinstance(exc, Interrupted):
        return None if flying else (128 + exc.signum, f"stopped by {exc} before the flight "
                                    "started; nothing was flown")
    if isinstance(exc, ConfigError):
        return EXIT_USAGE, str(exc)
    if isinstance(exc, Unavailable):
        return EXIT_UNAVAILABLE, str(exc)
    return EXIT_UNAVAILABLE, f"{exc}{hal_hint}"



def engage(app: Any) -> str | None:
    """Arm through the commander (pre-arm checks first): its refusal, or None when armed."""
    res = app.engage()
    return None if res.accepted else (res.reason or "refused")


def airborne(app: Any, in_air_cfg: Any) -> bool:
    """The commander is armed and the nav the chain flies on says the aircraft is in
    the air (:func:`flightsw.commander.in_air_nav`; unknown nav counts as in the air)."""
    from flightsw.commander import in_air_nav

    return bool(app.commander.armed and in_air_nav(app.nav, in_air_cfg))


@dataclass(frozen=True)
class Closed:
    """How the HAL stood when the flight was closed."""

    faulted: bool  # a fault had latched the outputs at failsafe
    failsafe_reason: str | None  # that fault's reason


def close_flight(app: Any, hal: Any) -> Closed:
    """The end of every flight, however it ended (also after an error).

    The HAL's latched fault is taken first; then the application is closed
    (the flight log flushed and closed), then the HAL (outputs to their
    failsafe values; on SITL the BYE to the simulator), even when closing
    the application failed.
    """
    closed = Closed(False, None)
    if hal is not None and hal.faulted:
        closed = Closed(True, hal.failsafe_reason)
    try:
        if app is not None:
            app.close()
    finally:
        if hal is not None:
            hal.close()
    return closed


# --------------------------------------------------------------- the summary


def read_flight(log_dir: Path) -> tuple[dict[str, np.ndarray], float]:
    """The flight arrays (t, x, ref, surfaces, thrust, u) of the flight log in
    ``log_dir`` (the last flight there: this run's), and the HAL time its
    records span, s (``duration_s`` of ``flightsw log --json``).

    Raises
    ------
    FlightLogError
        The log is missing or damaged (names the file and the offset).
    """
    from flightsw.flightlog.convert import flight_arrays
    from flightsw.flightlog.reader import read_log

    r = read_log(log_dir).records
    span = float(r["t"][-1] - r["t"][0]) if r.shape[0] else 0.0
    return flight_arrays(r), span


def flight_summary(app: Any, log_dir: Path) -> tuple[dict[str, Any], dict | None, str | None]:
    """The flight figures from the flight log: ``(figures, flight arrays, error)``.

    The figures are :func:`flightsw.vehicle.summarise`'s, with ``duration_s``
    the HAL time the log's records span (mission time stops in ``terminate``
    and ``standby``, so it would under-report the flight). No records (the arm
    was refused): ``flight_figures`` says so. A log that cannot be read is an
    error (its text third, the arrays None), not an empty flight.
    """
    from flightsw.flightlog.format import FlightLogError
    from flightsw.vehicle import summarise

    try:
        log, span = read_flight(log_dir)
    except FlightLogError as exc:
        return {"flight_figures": f"the flight log cannot be read: {exc}"}, None, str(exc)
    if log["t"].size == 0:
        return {"duration_s": 0.0, "flight_figures": "no telemetry was logged"}, log, None
    figures = summarise(log, app.af)
    figures["duration_s"] = span
    return figures, log, None


def executive_fields(stats: dict, lockstep: bool, loop_wall_s: float | None = None
                     ) -> dict[str, Any]:
    """``executive`` of the summary, the fields both launchers write."""
    return {"ticks": stats.get("ticks", 0), "slips": stats.get("slips", 0),
            "loop_wall_s": stats.get("wall_time_s", loop_wall_s or 0.0),
            "jitter_us": None if lockstep else stats.get("jitter_us"),
            "jitter_note": JITTER_NOTES[lockstep]}


def launcher_fields(app: Any, plan: FlightPlan, closed: Closed, *, stopped_by: str | None,
                    refused: str | None, wall0: float, run_wall0: float | None
                    ) -> dict[str, Any]:
    """The summary fields both launchers write (docs/launchers.md)."""
    return {
        "mission": app.mission.name, "mission_file": app.mission.source, "arch": app.arch,
        "final_mode": app.mode_name,
        "stopped_by": stopped_by,
        "ended_in_air": airborne(app, plan.vehicle.commander.in_air),
        "arm_refused": refused,
        "wall_time_s": time.monotonic() - wall0,
        "startup_wall_s": (run_wall0 - wall0) if run_wall0 is not None else None,
        "files": {"flight_log": plan.log_dir.name + "/",
                  "executive_stats": str(plan.stats_path)},
        "failsafe_during_flight": closed.faulted,
        "failsafe_reason": closed.failsafe_reason,
    }


def finish_summary(summary: dict[str, Any], app: Any) -> dict[str, Any]:
    """The vehicle's own account added, then strict JSON values (``nonfinite_fields``).

    A failsafe action of the commander (nav lost, task fault) is a failsafe
    during the flight too, when no fault had latched the outputs.
    """
    v = app.vehicle_summary()
    summary["vehicle"] = v
    cmd = v["commander"]
    if cmd["failsafe"] != "none" and not summary["failsafe_during_flight"]:
        summary["failsafe_during_flight"] = True
        summary["failsafe_reason"] = f"{cmd['failsafe']}: {cmd['failsafe_reason']}"
    summary, bad = clean_json(summary)
    summary["nonfinite_fields"] = bad  # null above because the value was inf or NaN
    return summary


def write_summary(out: Path, summary: dict[str, Any]) -> None:
    """``summary.json`` in ``out``, and the same on stdout."""
    text = dumps(summary)
    (out / "summary.json").write_text(text + "\n")
    print(text)


def exit_status(sig: StopSignals, summary: dict[str, Any], log_error: str | None,
                progress: Progress, out: Path, sim_exited: bool = False) -> int:
    """The exit code after a written summary (docs/launchers.md, "Exit codes")."""
    if log_error is not None:
        progress.say(f"the flight log cannot be read: {log_error}")
    if sig.exit_code is not None:
        progress.say(f"stopped by {sig.name}; summary and log written to {out}")
        return sig.exit_code
    if sim_exited:
        return EXIT_UNAVAILABLE
    if (summary["arm_refused"] is not None or summary["failsafe_during_flight"]
            or log_error is not None):
        return EXIT_FLIGHT
    return EXIT_OK


# ---------------------------------------------------------------------- progress


class Progress:
    """One line per step on stderr (``<prog>: <what>``), flushed at once."""

    def __init__(self, prog: str, stream: Any = None, heartbeat_s: float = 5.0,
                 quiet: bool = False):
        self.prog = prog
        self.stream = stream
        self.heartbeat_s = heartbeat_s
        self.quiet = quiet
        self.t0 = time.monotonic()
        # re-entrant: a signal handler (main thread) may say something while the
        # main thread is inside say()
        self._lock = threading.RLock()

    def say(self, msg: str) -> None:
        if self.quiet:
            return
        with self._lock:
            print(f"{self.prog}: {msg}", file=self.stream or sys.stderr, flush=True)

    @contextmanager
    def step(self, what: str, done: str | None = None) -> Iterator[None]:
        """``what...`` now, ``still <what> (N s)`` every heartbeat, ``<done> (N s)`` at the end."""
        t0 = time.monotonic()
        self.say(f"{what}...")
        stop = threading.Event()

        def beat() -> None:
            while not stop.wait(self.heartbeat_s):
                self.say(f"still {what} ({time.monotonic() - t0:.0f} s)")

        th = threading.Thread(target=beat, name="progress", daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()
        self.say(f"{done or what + ': done'} ({time.monotonic() - t0:.1f} s)")


class FlightWatch:
    """Periodic flight progress (sim time, mode) and a watch on the simulator process.

    Every ``every_s`` of wall time prints ``flying: t = ... s of ... s``; every
    half second checks ``proc`` (the simulator): if it has exited, says so and
    calls ``stop`` so the flight ends instead of ticking on a lost link. With
    ``nav_lost`` (True once the vehicle took its nav-lost failsafe action) the
    stop waits for that action, at most ``nav_lost_wait_s`` of wall time, so
    the flight log and the summary show what the vehicle did when its world
    went silent (the nav gate's action, not just the launcher's stop).
    """

    def __init__(self, progress: Progress, sim_time: Callable[[], float], total_s: float | None,
                 stop: Callable[[], None], every_s: float = 10.0, proc: Any = None,
                 mode: Callable[[], str | None] | None = None,
                 nav_lost: Callable[[], bool] | None = None, nav_lost_wait_s: float = 5.0):
        self.progress = progress
        self.sim_time = sim_time
        self.total_s = total_s
        self.stop_flight = stop
        self.every_s = every_s
        self.proc = proc
        self.mode = mode
        self.nav_lost = nav_lost
        self.nav_lost_wait_s = nav_lost_wait_s
        self.sim_exit: int | None = None
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._loop, name="flight-watch", daemon=True)

    def __enter__(self) -> FlightWatch:
        self._t0 = time.monotonic()
        self._th.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._th.join()

    def _loop(self) -> None:
        next_line = self._t0 + self.every_s if self.every_s > 0 else math.inf
        stop_at = math.inf
        while not self._stop.wait(0.05 if stop_at < math.inf else 0.5):
            if self.proc is not None and self.sim_exit is None:
                rc = self.proc.poll()
                if rc is not None:
                    self.sim_exit = rc
                    if self.nav_lost is None:
                        stop_at = 0.0
                        self.progress.say(f"the simulator exited (code {rc}) during the "
                                          "flight; stopping")
                    else:
                        stop_at = time.monotonic() + self.nav_lost_wait_s
                        self.progress.say(f"the simulator exited (code {rc}) during the "
                                          "flight; stopping once the vehicle has taken its "
                                          "nav-lost action")
            if stop_at < math.inf and (self.nav_lost is None or self.nav_lost()
                                       or time.monotonic() >= stop_at):
                stop_at = math.inf
                self.stop_flight()
            now = time.monotonic()
            if now >= next_line:
                next_line += self.every_s
                self.progress.say(self.line(now - self._t0))

    def line(self, wall_s: float) -> str:
        t = self.sim_time()
        of = f" of {self.total_s:.0f} s" if self.total_s is not None else ""
        mode = self.mode() if self.mode is not None else None
        m = f", mode {mode}" if mode else ""
        factor = f", {t / wall_s:.1f}x real time" if wall_s > 0 else ""
        return f"flying: t = {t:.1f} s{of} simulated{m}{factor}"


# ----------------------------------------------------------------------- signals


#: what a stop signal does during a flight (:func:`stop_decision`)
STOP, WARN, FORCE = "stop", "warn", "force"


def stop_decision(in_air: bool, now: float, warned_at: float | None, window_s: float) -> str:
    """What a stop signal does to a flight on the onboard binding.

    Parameters
    ----------
    in_air
        The commander is armed and the aircraft in the air (:func:`airborne`).
    now, warned_at
        Wall time of this signal, and of the last one that only warned (None:
        none yet), s.
    window_s
        How long after a warning a second signal forces the stop, s.

    Returns
    -------
    str
        :data:`STOP` (on the ground or disarmed: the first signal stops),
        :data:`WARN` (in the air: keep flying, say how to force the stop),
        or :data:`FORCE` (in the air, a second signal within ``window_s`` of
        the warning: stop, the outputs go to failsafe in the air).
    """
    if not in_air:
        return STOP
    if warned_at is not None and 0.0 <= now - warned_at <= window_s:
        return FORCE
    return WARN


class StopSignals:
    """SIGINT and SIGTERM as a clean stop.

    Before :meth:`attach`: a signal raises :class:`Interrupted` (nothing is
    flying; the caller's ``finally`` stops what was started). After
    ``attach(stop)``: the first signal calls ``stop()`` (the executive ends
    its tick and returns; the launcher writes its summary and log); a second
    one raises :class:`Interrupted`. The previous handlers come back on exit.

    ``attach(stop, in_air=..., say=...)`` (the onboard binding): a signal while
    ``in_air()`` is true only warns (``say``) and the flight goes on; another
    within ``window_s`` forces the stop (:func:`stop_decision`).
    """

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.signum: int | None = None
        self._clock = clock
        self._stop: Callable[[], None] | None = None
        self._in_air: Callable[[], bool] | None = None
        self._say: Callable[[str], None] | None = None
        self._window_s = FORCE_STOP_WINDOW_S
        self._warned_at: float | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def attach(self, stop: Callable[[], None], in_air: Callable[[], bool] | None = None,
               say: Callable[[str], None] | None = None,
               window_s: float = FORCE_STOP_WINDOW_S) -> None:
        self._stop = stop
        self._in_air = in_air
        self._say = say
        self._window_s = window_s

    def detach(self) -> None:
        self._stop = None

    @property
    def name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum is not None else None

    @property
    def exit_code(self) -> int | None:
        return 128 + self.signum if self.signum is not None else None

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is None and self._stop is not None:
            if self._in_air is not None:
                now = self._clock()
                what = stop_decision(self._in_air(), now, self._warned_at, self._window_s)
                if what == WARN:
                    self._warned_at = now
                    if self._say is not None:
                        self._say(f"in the air: still flying; send the signal again within "
                                  f"{self._window_s:g} s to force the stop (outputs to "
                                  "failsafe)")
                    return
            self.signum = signum
            self._stop()
            return
        self.signum = self.signum or signum
        raise Interrupted(signum)


# -------------------------------------------------------------------------- JSON


def clean_json(obj: Any, path: str = "") -> tuple[Any, list[str]]:
    """``obj`` with every non-finite float replaced by None, and the keys replaced.

    JSON has no Infinity or NaN: a diverged flight's figures become null and
    the summary lists them (``nonfinite_fields``) so a reader knows why.
    """
    bad: list[str] = []

    def walk(o: Any, p: str) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            bad.append(p or "<root>")
            return None
        if isinstance(o, dict):
            return {k: walk(v, f"{p}.{k}" if p else str(k)) for k, v in o.items()}
        if isinstance(o, (list, tuple)):
            return [walk(v, f"{p}[{i}]") for i, v in enumerate(o)]
        if hasattr(o, "item") and callable(o.item) and getattr(o, "shape", None) == ():
            return walk(o.item(), p)  # numpy scalar
        return o

    return walk(obj, path), bad


def dumps(obj: Any) -> str:
    """Strict JSON (never Infinity/NaN: :func:`clean_json` first)."""
    return json.dumps(obj, indent=2, allow_nan=False)
