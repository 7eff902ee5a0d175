"""``python -m flightsw run``: the flight software on the binding its config names.

``hal: sitl`` connects to a simulator already serving (``python -m sim serve``
on the port of ``config/hal/sitl.yaml``); ``hal: hardware`` drives the servo
and ECU outputs and reads the INS of ``config/hal/hardware.yaml``. The gain
schedule is the built file (``python -m flightsw schedule build``), checked
against the inputs it was designed from; nothing is designed here.
What a user sees of it is documented in docs/launchers.md.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.launch import (
    EXIT_FLIGHT,
    EXIT_OK,
    EXIT_UNAVAILABLE,
    EXIT_USAGE,
    JITTER_NOTES,
    FlightWatch,
    Interrupted,
    Parser,
    Progress,
    StopSignals,
    Unavailable,
    UsageError,
    app_kwargs,
    check_flight_inputs,
    clean_json,
    command_name,
    dumps,
    engage,
    final_mode,
    flight_summary,
    int_range,
    load_flight_config,
    out_dir,
    seconds,
    telemetry_arrays,
)
from src_common.config import ConfigError

NAME = "flightsw run"

DESCRIPTION = """\
Run the flight software on the binding its flight config names.

  hal: sitl      connect to a simulator that is already serving
                 (start one with: {sim} serve); its port is config/hal/sitl.yaml's
  hal: hardware  drive the servo and engine outputs and read the INS of
                 config/hal/hardware.yaml

Every argument and config is checked first, and the mission against the
flight envelope. The gain schedule is the file built by
  {cmd} schedule build --config NAME
(the config's schedule_file, else out/schedule/NAME.npz); a file that no
longer matches its inputs is refused with the command that rebuilds it.

Without --duration the flight software runs until it is stopped: Ctrl-C or
SIGTERM ends the flight cleanly (outputs to failsafe), and the summary and
the flight log are still written into --out."""

EPILOG = """\
examples:
  {sim} serve --lockstep --port 14560 &
  {cmd} run --config sitl --duration 60 --port 14560

exit codes: 0 ran to --duration; 1 the flight ended in a latched fault
(failsafe) or the arm was refused; 2 a bad argument, config, mission or
schedule file (nothing was started); 3 the simulator or the hardware could not
be reached; 130 stopped by Ctrl-C, 143 by SIGTERM (summary and log written)."""


def build_parser(prog: str | None = None) -> Parser:
    """The arguments of ``flightsw run``."""
    from flightsw.executive import add_stats_argument

    cmd = command_name()
    sim = "src-sim" if cmd == "src-flightsw" else "python -m sim"
    ap = Parser(prog=prog or f"{cmd} run", description=DESCRIPTION.format(cmd=cmd, sim=sim),
                epilog=EPILOG.format(cmd=cmd, sim=sim))
    ap.add_argument("--config", required=True, metavar="NAME|FILE",
                    help="flight config: config/flight/NAME.yaml or a file")
    ap.add_argument("--mission", default=None, metavar="NAME|FILE",
                    help="mission: config/missions/NAME.yaml or a file (default: the config's)")
    ap.add_argument("--duration", type=seconds, default=None, metavar="S",
                    help="seconds to run (default: until stopped)")
    ap.add_argument("--schedule", default=None, metavar="FILE",
                    help="the built gain schedule (default: the config's schedule_file, else "
                         "out/schedule/NAME.npz)")
    ap.add_argument("--port", type=int_range(1, 65535), default=None, metavar="N",
                    help="hal: sitl: the simulator's UDP port on 127.0.0.1 (default: "
                         "config/hal/sitl.yaml's)")
    ap.add_argument("--out", default="out/run", metavar="DIR",
                    help="folder for the summary, the flight log and statistics "
                         "(default: out/run)")
    ap.add_argument("--progress", type=float, default=10.0, metavar="S",
                    help="a progress line every S wall seconds while running (0: none; "
                         "default 10)")
    add_stats_argument(ap)
    return ap


class Plan:
    """Everything checked before anything starts."""

    def __init__(self, a: Any):
        from flightsw.executive import load_executive_config
        from flightsw.mission_check import load_flight_envelope

        if not (a.progress >= 0 and a.progress < float("inf")):
            raise UsageError(f"--progress {a.progress}: expected a finite number of "
                             "seconds >= 0")
        envelope = load_flight_envelope()
        self.cfg = load_flight_config(a.config, envelope)
        self.binding = self.cfg.str("hal", "sitl", choices=("sitl", "hardware"))
        self.airframe, self.mission = check_flight_inputs(self.cfg, a.mission)
        self.mission_arg = a.mission
        self.exe_cfg = load_executive_config()
        if self.binding == "sitl":
            from flightsw.hal.config import load_sitl_config

            self.hal_cfg = load_sitl_config()
        else:
            from flightsw.hal.config import load_hardware_config

            self.hal_cfg = load_hardware_config()
        self.schedule_path, self.schedule = _load_schedule(a, self.cfg)
        self.out = out_dir(a.out)
        self.log_dir = self.out / "log"
        self.stats_path = Path(a.stats_json) if a.stats_json else self.out / \
            "executive_stats.json"
        if not self.stats_path.parent.is_dir():
            raise UsageError(f"--stats-json {a.stats_json}: no such folder "
                             f"{self.stats_path.parent}")
        self.duration = a.duration
        if a.port is not None and self.binding != "sitl":
            raise UsageError(f"--port is for hal: sitl; {self.cfg.path} has hal: "
                             f"{self.binding}")
        self.port = a.port


def _load_schedule(a: Any, cfg: Any) -> tuple[Path | None, Any]:
    """The built gain schedule for this flight config, checked against its inputs."""
    try:
        from flightsw.control import artifact as art
    except ImportError:  # pragma: no cover - a checkout without built schedules
        return None, None
    config = a.config
    path = Path(a.schedule) if a.schedule else art.default_schedule_path(config)
    if not path.exists():
        raise UsageError(f"no gain schedule at {path}; build it with: "
                         f"{art.rebuild_command(config, path)}")
    try:
        loaded = art.load_schedule_artifact(path, art.flight_schedule_spec(config).expect())
    except ValueError as exc:  # ScheduleError: one line with the rebuild command
        raise UsageError(str(exc)) from None
    return path, loaded.schedule


def _make_hal(plan: Plan) -> Any:
    if plan.binding == "sitl":
        from flightsw.hal.sitl import SitlHal

        return SitlHal(plan.hal_cfg, port=plan.port)
    from flightsw.hal.base import HalError
    from flightsw.hal.hardware import HardwareHal

    try:
        return HardwareHal(plan.hal_cfg)
    except (OSError, ImportError, HalError) as exc:
        raise Unavailable(f"the hardware of {plan.hal_cfg.source} is not available: "
                          f"{exc}") from None


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flightsw run``; returns the exit status (docs/launchers.md)."""
    wall0 = time.monotonic()
    a = build_parser().parse_args(argv)
    progress = Progress(NAME)
    try:
        plan = Plan(a)
    except (ConfigError, UsageError) as exc:
        print(f"{NAME}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    return _run(a, plan, progress, wall0)


def _run(a: Any, plan: Plan, progress: Progress, wall0: float) -> int:
    from flightsw.executive import Executive
    from flightsw.hal.base import HalError
    from flightsw.vehicle import FlightApp

    hal = app = exe = stats = watch = None
    refused: str | None = None
    run_wall0: float | None = None
    error: tuple[int, str] | None = None
    faulted: tuple[bool, str | None] = (False, None)
    sig = StopSignals()
    with sig:
        try:
            hal = _make_hal(plan)
            # build and warm up before connecting: a real-time server starts
            # stepping at HELLO
            with progress.step("building the flight software", "flight software built"):
                app = FlightApp(hal, plan.cfg, plan.mission_arg,
                                **app_kwargs(schedule=plan.schedule, log_dir=plan.log_dir))
            with progress.step("warming up the control chain", "warmed up"):
                app.warm_up()
            if plan.binding == "sitl":
                host, port = hal.addr
                with progress.step(f"connecting to the simulator at {host}:{port}",
                                   "connected"):
                    try:
                        hal.connect()
                    except HalError as exc:
                        cmd = "src-sim" if command_name() == "src-flightsw" else "python -m sim"
                        raise Unavailable(f"{exc}: is a simulator serving there? start one "
                                          f"with: {cmd} serve --port {port}") from None
            exe = Executive(hal, plan.exe_cfg)
            app.bind(exe)
            refused = engage(app, hal)
            if refused is None:
                sig.attach(exe.stop)
                until = (f"for {plan.duration:g} s" if plan.duration is not None
                         else "until stopped (Ctrl-C)")
                progress.say(f"running '{plan.mission.name}' on {plan.binding} {until}")
                run_wall0 = time.monotonic()
                watch = FlightWatch(progress, hal.time_s, plan.duration, exe.stop, a.progress,
                                    None, lambda: final_mode(app))
                with watch:
                    stats = exe.run(duration_s=plan.duration, stats_json=plan.stats_path)
                sig.detach()
            else:
                progress.say(f"arm refused: {refused}")
        except Interrupted as exc:
            if run_wall0 is None:
                error = (128 + exc.signum, f"stopped by {exc} before the flight started; "
                         "nothing was flown")
        except Unavailable as exc:
            error = (EXIT_UNAVAILABLE, str(exc))
        except HalError as exc:
            error = (EXIT_UNAVAILABLE, str(exc))
        except ConfigError as exc:
            error = (EXIT_USAGE, str(exc))
        finally:
            if hal is not None:
                faulted = (bool(hal.faulted), hal.failsafe_reason)
            try:
                close = getattr(app, "close", None)
                if callable(close):
                    close()  # flushes and closes the flight log
            finally:
                if hal is not None:
                    hal.close()  # outputs to failsafe on the way out
    if error is not None:
        print(f"{NAME}: {error[1]}", file=sys.stderr)
        return error[0]
    if stats is None and exe is not None and run_wall0 is not None:
        stats = exe.stats()
    summary = _summary(plan, app, stats or {}, faulted, sig.name, refused, wall0, run_wall0)
    text = dumps(summary)
    (plan.out / "summary.json").write_text(text + "\n")
    print(text)
    if sig.exit_code is not None:
        progress.say(f"stopped by {sig.name}; summary and log written to {plan.out}")
        return sig.exit_code
    if refused is not None or faulted[0]:
        return EXIT_FLIGHT
    return EXIT_OK


def _summary(plan: Plan, app: Any, stats: dict, faulted: tuple, stopped_by: str | None,
             refused: str | None, wall0: float, run_wall0: float | None) -> dict[str, Any]:
    log = telemetry_arrays(app, plan.log_dir)
    np.savez_compressed(plan.out / "flight_log.npz", **log)
    summary = flight_summary(app, log)
    lockstep = bool(app.hal.lockstep)
    summary.update({
        "mission": app.mission.name, "mission_file": app.mission.source, "arch": app.arch,
        "binding": plan.binding,
        "schedule_file": str(plan.schedule_path) if plan.schedule_path else None,
        "final_mode": final_mode(app),
        "stopped_by": stopped_by,
        "arm_refused": refused,
        "wall_time_s": time.monotonic() - wall0,
        "startup_wall_s": (run_wall0 - wall0) if run_wall0 is not None else None,
        "executive": {"ticks": stats.get("ticks", 0), "slips": stats.get("slips", 0),
                      "hal_time_s": stats.get("sim_time_s", 0.0),
                      "loop_wall_s": stats.get("wall_time_s", 0.0),
                      "jitter_us": None if lockstep else stats.get("jitter_us"),
                      "jitter_note": JITTER_NOTES[lockstep]},
        "files": {"flight_log": plan.log_dir.name + "/", "telemetry": "flight_log.npz",
                  "executive_stats": str(plan.stats_path)},
        "failsafe_during_flight": faulted[0],
        "failsafe_reason": faulted[1] if faulted[0] else None,
    })
    vehicle = getattr(app, "vehicle_summary", None)
    if callable(vehicle):
        v = vehicle()
        summary["vehicle"] = v
        if v["commander"]["failsafe"] != "none" and not faulted[0]:
            # a failsafe action of the commander (nav lost, task fault) is one too
            summary["failsafe_during_flight"] = True
            summary["failsafe_reason"] = (f"{v['commander']['failsafe']}: "
                                          f"{v['commander']['failsafe_reason']}")
    summary, bad = clean_json(summary)
    summary["nonfinite_fields"] = bad
    return summary
