"""What the launchers (``flightsw sitl``, ``flightsw run``) share: how a user meets them.

- argument types that say what was expected (:func:`seconds`, :func:`speed`,
  :func:`seed`), and a parser whose errors are one line (:class:`Parser`);
- the flight config read and checked before anything starts
  (:func:`load_flight_config`), a binary file named as such;
- progress lines on stderr, with a heartbeat for a long step
  (:class:`Progress`);
- SIGINT and SIGTERM turned into a clean stop of the executive
  (:class:`StopSignals`);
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
from pathlib import Path
from typing import Any

import numpy as np

from src_common.config import ConfigError, Section, load_yaml, resolve_config

EXIT_OK = 0
EXIT_FLIGHT = 1  # the flight ended in a latched fault (failsafe) or the arm was refused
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
    "telemetry_log_hz": "telemetry log rate, Hz",
    "schedule_file": "the built gain schedule (python -m flightsw schedule build)",
    "notes": "free text",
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


def seed(text: str) -> int:
    """A turbulence seed: an integer 0 .. 2**32 - 1 (it travels as 32 bits)."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 0..4294967295, "
                                         f"got {text!r}") from None
    if not 0 <= v <= 0xFFFFFFFF:
        raise argparse.ArgumentTypeError(f"expected an integer 0..4294967295, got {text!r}")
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


def out_dir(path: str, what: str = "--out") -> Path:
    """Create the output folder now, so a bad path fails before anything starts."""
    p = Path(path)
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
    cfg.float("telemetry_log_hz", 20.0, positive=True)
    sch = cfg.section("schedule", required=False)
    for k in sch.data:
        if k not in ("alt_m", "mach"):
            raise ConfigError(path, sch._key(str(k)), "unknown key; expected alt_m or mach")
    if sch.has("alt_m"):
        alts = _numbers(sch, "alt_m")
        if envelope is not None and (alts[0] < envelope.altitude_min_m
                                     or alts[-1] > envelope.altitude_max_m):
            raise ConfigError(path, sch._key("alt_m"), f"outside the flight envelope "
                              f"{envelope.altitude_min_m:g}..{envelope.altitude_max_m:g} m")
    if sch.has("mach"):
        machs = _numbers(sch, "mach")
        if envelope is not None and (machs[0] < envelope.mach_min
                                     or machs[-1] > envelope.mach_max):
            raise ConfigError(path, sch._key("mach"), f"outside the flight envelope "
                              f"Mach {envelope.mach_min:g}..{envelope.mach_max:g}")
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


# ------------------------------------------------------------ the application


def app_kwargs(**candidates: Any) -> dict[str, Any]:
    """The keyword arguments (flight-log folder, schedule) the flight application takes."""
    import inspect

    from flightsw.vehicle import FlightApp

    params = inspect.signature(FlightApp).parameters
    return {k: v for k, v in candidates.items() if k in params and v is not None}


def telemetry_arrays(app: Any, log_dir: Path) -> dict[str, np.ndarray]:
    """The flight's telemetry arrays (t, x, ref, surfaces, thrust, u).

    From the flight log the application wrote (``log_dir``), or from its
    in-memory telemetry where it keeps one.
    """
    trimmed = getattr(app, "trimmed_log", None)
    if callable(trimmed):
        return trimmed()
    from flightsw.flightlog.convert import flight_arrays
    from flightsw.flightlog.reader import read_log

    try:
        return flight_arrays(read_log(log_dir).records)
    except (OSError, ValueError):
        empty = np.zeros((0, 12))
        return {"t": np.zeros(0), "x": empty, "ref": empty.copy(),
                "surfaces": np.zeros((0, 4)), "thrust": np.zeros(0), "u": np.zeros((0, 5))}


def engage(app: Any, hal: Any) -> str | None:
    """Arm (through the commander when the application has one); the refusal, or None."""
    fn = getattr(app, "engage", None)
    if fn is None:
        hal.arm()  # an application without a commander: arm the HAL directly
        return None
    res = fn()
    if res is False:
        return "refused"
    if isinstance(res, str):
        return res or None
    if res is not None and hasattr(res, "accepted"):  # the commander's CommandResult
        return None if res.accepted else (getattr(res, "reason", "") or "refused")
    if res is not None and hasattr(res, "ok") and not res.ok:
        summary = getattr(res, "summary", None)
        return summary() if callable(summary) else str(res)
    return None


def final_mode(app: Any) -> str | None:
    m = getattr(app, "mode_name", None)
    if callable(m):
        m = m()
    return None if m is None else str(m)


def flight_summary(app: Any, log: dict) -> dict[str, Any]:
    """The lead's :func:`summarise` on the log, or nulls (with the reason) for no log."""
    from flightsw.vehicle import summarise

    if log["t"].size == 0:
        return {"duration_s": 0.0, "flight_figures": "no telemetry was logged"}
    return summarise(log, app.af)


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
        self._lock = threading.Lock()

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
    calls ``stop`` so the flight ends instead of ticking on a lost link.
    """

    def __init__(self, progress: Progress, sim_time: Callable[[], float], total_s: float | None,
                 stop: Callable[[], None], every_s: float = 10.0, proc: Any = None,
                 mode: Callable[[], str | None] | None = None):
        self.progress = progress
        self.sim_time = sim_time
        self.total_s = total_s
        self.stop_flight = stop
        self.every_s = every_s
        self.proc = proc
        self.mode = mode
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
        while not self._stop.wait(0.5):
            if self.proc is not None and self.sim_exit is None:
                rc = self.proc.poll()
                if rc is not None:
                    self.sim_exit = rc
                    self.progress.say(f"the simulator exited (code {rc}) during the flight; "
                                      "stopping")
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


class StopSignals:
    """SIGINT and SIGTERM as a clean stop.

    Before :meth:`attach`: a signal raises :class:`Interrupted` (nothing is
    flying; the caller's ``finally`` stops what was started). After
    ``attach(stop)``: the first signal calls ``stop()`` (the executive ends
    its tick and returns; the launcher writes its summary and log); a second
    one raises :class:`Interrupted`. The previous handlers come back on exit.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self._stop: Callable[[], None] | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> StopSignals:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def attach(self, stop: Callable[[], None]) -> None:
        self._stop = stop

    def detach(self) -> None:
        self._stop = None

    @property
    def name(self) -> str | None:
        return signal.Signals(self.signum).name if self.signum is not None else None

    @property
    def exit_code(self) -> int | None:
        return 128 + self.signum if self.signum is not None else None

    def _handle(self, signum: int, frame: Any) -> None:
        first = self.signum is None
        self.signum = signum
        if first and self._stop is not None:
            self._stop()
            return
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
