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

from flightsw.launch import (
    FORCE_STOP_WINDOW_S,
    FlightPlan,
    FlightWatch,
    Interrupted,
    Parser,
    Progress,
    StopSignals,
    Unavailable,
    UsageError,
    airborne,
    close_flight,
    command_name,
    engage,
    executive_fields,
    exit_status,
    finish_summary,
    flight_summary,
    int_range,
    launcher_fields,
    launcher_main,
    seconds,
    start_error,
    write_summary,
)
from src_common.config import ConfigError

NAME = "flightsw run"
#: the bindings that fly a real aircraft: no --duration, and a first stop signal
#: in the air does not stop (docs/launchers.md, "Stopping")
ONBOARD_BINDINGS = ("hardware",)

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

Stopping. hal: sitl runs for --duration, or until Ctrl-C or SIGTERM, which
end the flight at once (outputs to failsafe: the simulation ends).
hal: hardware has no --duration: the onboard flight software runs until it is
stopped, and a stop in the air is the loss of this pitch-unstable aircraft.
The first Ctrl-C or SIGTERM while it is armed and in the air does not stop: it
says so and the aircraft flies on; a second one within {window:g} s forces the
stop (outputs to failsafe). On the ground or disarmed the first one stops.
The summary and the flight log are written into --out either way."""

EPILOG = """\
examples:
  {sim} serve --lockstep --port 14560 &
  {cmd} run --config sitl --duration 60 --port 14560

exit codes: 0 ran to --duration; 1 a failsafe during the flight, the arm was
refused, or the flight log cannot be read back; 2 a bad argument, config,
mission or schedule file (nothing was started); 3 the simulator or the
hardware could not be reached; 130 stopped by Ctrl-C, 143 by SIGTERM (summary
and log written)."""


def build_parser(prog: str | None = None) -> Parser:
    """The arguments of ``flightsw run``."""
    from flightsw.executive import add_stats_argument

    cmd = command_name()
    sim = "src-sim" if cmd == "src-flightsw" else "python -m sim"
    ap = Parser(prog=prog or f"{cmd} run",
                description=DESCRIPTION.format(cmd=cmd, sim=sim, window=FORCE_STOP_WINDOW_S),
                epilog=EPILOG.format(cmd=cmd, sim=sim))
    ap.add_argument("--config", required=True, metavar="NAME|FILE",
                    help="flight config: config/flight/NAME.yaml or a file")
    ap.add_argument("--mission", default=None, metavar="NAME|FILE",
                    help="mission: config/missions/NAME.yaml or a file (default: the config's)")
    ap.add_argument("--duration", type=seconds, default=None, metavar="S",
                    help="hal: sitl: seconds to run (default: until stopped); refused on "
                         "hal: hardware")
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


class Plan(FlightPlan):
    """Everything checked before anything starts: :class:`FlightPlan`, then the built
    gain schedule."""

    def __init__(self, a: Any):
        super().__init__(a)
        self.schedule_path, self.schedule = _load_schedule(a)
        self.duration = a.duration
        self.port = a.port
        self.onboard = self.binding in ONBOARD_BINDINGS

    def check_binding(self, a: Any) -> None:
        if a.port is not None and self.binding != "sitl":
            raise UsageError(f"--port is for hal: sitl; {self.cfg.path} has hal: "
                             f"{self.binding}")
        if a.duration is not None and self.binding in ONBOARD_BINDINGS:
            raise UsageError(f"--duration is not for hal: {self.binding} ({self.cfg.path}): "
                             "the onboard flight software runs until stopped")

    def load_hal_config(self) -> Any:
        if self.binding == "sitl":
            from flightsw.hal.config import load_sitl_config

            return load_sitl_config()
        from flightsw.hal.config import load_hardware_config

        return load_hardware_config()


def _load_schedule(a: Any) -> tuple[Path, Any]:
    """The built gain schedule for this flight config, checked against its inputs."""
    from flightsw.control import artifact as art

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
    return launcher_main(NAME, build_parser, Plan, _run, argv)


def _run(a: Any, plan: Plan, progress: Progress, wall0: float) -> int:
    from flightsw.executive import Executive
    from flightsw.hal.base import HalError
    from flightsw.vehicle import FlightApp

    hal = app = exe = stats = None
    refused: str | None = None
    run_wall0: float | None = None
    error: tuple[int, str] | None = None
    sig = StopSignals()
    with sig:
        try:
            hal = _make_hal(plan)
            # build and warm up before connecting: a real-time server starts
            # stepping at HELLO
            with progress.step("building the flight software", "flight software built"):
                app = FlightApp(hal, plan.cfg, plan.mission_arg, schedule=plan.schedule,
                                log_dir=plan.log_dir)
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
            refused = engage(app)
            if refused is None:
                if plan.onboard:
                    in_air_cfg = plan.vehicle.commander.in_air
                    sig.attach(exe.stop, in_air=lambda: airborne(app, in_air_cfg),
                               say=progress.say)
                else:
                    sig.attach(exe.stop)
                until = (f"for {plan.duration:g} s" if plan.duration is not None
                         else "until stopped (Ctrl-C)")
                progress.say(f"running '{plan.mission.name}' on {plan.binding} {until}")
                run_wall0 = time.monotonic()
                watch = FlightWatch(progress, hal.time_s, plan.duration, exe.stop, a.progress,
                                    None, lambda: app.mode_name)
                with watch:
                    stats = exe.run(duration_s=plan.duration, stats_json=plan.stats_path)
                sig.detach()
            else:
                progress.say(f"arm refused: {refused}")
        except (Interrupted, Unavailable, HalError, ConfigError) as exc:
            error = start_error(exc, run_wall0 is not None)
        finally:
            closed = close_flight(app, hal)
    if error is not None:
        print(f"{NAME}: {error[1]}", file=sys.stderr)
        return error[0]
    if stats is None and exe is not None and run_wall0 is not None:
        stats = exe.stats()
    summary, log_error = _summary(plan, app, stats or {}, closed, sig.name, refused, wall0,
                                  run_wall0)
    write_summary(plan.out, summary)
    return exit_status(sig, summary, log_error, progress, plan.out)


def _summary(plan: Plan, app: Any, stats: dict, closed: Any, stopped_by: str | None,
             refused: str | None, wall0: float, run_wall0: float | None
             ) -> tuple[dict[str, Any], str | None]:
    summary, _, log_error = flight_summary(app, plan.log_dir)
    summary.update(launcher_fields(app, plan, closed, stopped_by=stopped_by, refused=refused,
                                   wall0=wall0, run_wall0=run_wall0))
    lockstep = bool(app.hal.lockstep)
    summary["binding"] = plan.binding
    summary["schedule_file"] = str(plan.schedule_path)
    summary["executive"] = {**executive_fields(stats, lockstep),
                            "hal_time_s": stats.get("sim_time_s", 0.0)}
    parser = getattr(app.hal, "parser", None)
    if parser is not None:
        # the nav input's frames: taken, and dropped (bad CRC, invalid or replayed)
        summary["nav_frames"] = {k: int(getattr(parser, k)) for k in (
            "frames", "crc_errors", "invalid", "replayed", "resets", "dropped_bytes")}
    return finish_summary(summary, app), log_error
