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
from dataclasses import dataclass, replace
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
from src_common.config import ConfigError, Section, resolve_config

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
The summary and the flight log are written into --out either way.

Onboard profile. A flight config with an onboard: section names the HAL
config (channel map, failsafe positions, nav input), the folder for the
summary and the flight log (the default of --out), and the ground link
(ground stations, signing key); docs/deploy.md. With a link: section the
ground link runs beside the flight (--no-link: without it).

--dry-run checks every config and the schedule, then the hardware interfaces
without moving a surface: the I2C bus opened and the PCA9685 read (nothing
written, no output enabled), each PWM sysfs chip and channel present, the nav
device or port opened. One PASS/FAIL line per item; exit 0 when all pass."""

EPILOG = """\
examples:
  {sim} serve --lockstep --port 14560 &
  {cmd} run --config sitl --duration 60 --port 14560

  {cmd} run --config /etc/src-flightsw/onboard.yaml --dry-run

exit codes: 0 ran to --duration (--dry-run: every item passed); 1 a failsafe
during the flight, the arm was refused, or the flight log cannot be read back
(--dry-run: an item failed); 2 a bad argument, config, mission or schedule
file (nothing was started); 3 the simulator or the hardware could not be
reached; 130 stopped by Ctrl-C, 143 by SIGTERM (summary and log written)."""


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
                         "out/schedule/NAME.npz, else the one an onboard install carries)")
    ap.add_argument("--port", type=int_range(1, 65535), default=None, metavar="N",
                    help="hal: sitl: the simulator's UDP port on 127.0.0.1 (default: "
                         "config/hal/sitl.yaml's)")
    ap.add_argument("--out", default=None, metavar="DIR",
                    help="folder for the summary, the flight log and statistics "
                         "(default: the config's onboard.log_dir, else out/run)")
    ap.add_argument("--no-link", action="store_true",
                    help="no ground link even when the config's onboard.link names one")
    ap.add_argument("--arm", choices=("start", "ground"), default="start",
                    help="start: arm at the start through the pre-arm checks (the default; "
                         "refused: exit 1); ground: start in standby, outputs safe, and let "
                         "the ground station arm over the link (the pre-arm checks apply "
                         "then): the onboard service's way, needs onboard.link")
    ap.add_argument("--dry-run", action="store_true",
                    help="check the configs, the schedule and the hardware interfaces "
                         "without moving a surface, one PASS/FAIL line each, and exit")
    ap.add_argument("--progress", type=float, default=10.0, metavar="S",
                    help="a progress line every S wall seconds while running (0: none; "
                         "default 10)")
    add_stats_argument(ap)
    return ap


# ------------------------------------------------------------------ onboard profile

#: keys of a flight config's ``onboard:`` section (docs/deploy.md)
ONBOARD_KEYS = ("hal_config", "log_dir", "link", "preflight")
ONBOARD_LINK_KEYS = ("config", "bind_port", "gcs", "signing_key")
ONBOARD_PREFLIGHT_KEYS = ("nav_wait_s", "gcs_wait_s")


@dataclass(frozen=True)
class OnboardProfile:
    """A flight config's ``onboard:`` section, checked (docs/deploy.md).

    ``hal_config``: the HAL config file (channel map, failsafe positions, nav
    input); ``log_dir``: the default ``--out`` (summary, ``log/``, statistics),
    None: ``out/run``; ``link``: the ground link's config with the profile's
    ground stations, bind port and signing key, None: no ground link;
    ``nav_wait_s``, ``gcs_wait_s``: how long the preflight listens for nav
    frames and for a ground station's HEARTBEAT.
    """

    source: str
    hal_config: str | Path | None
    log_dir: Path | None
    link: Any
    nav_wait_s: float
    gcs_wait_s: float


def _profile_path(cfg_path: Path, value: str) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else (cfg_path.parent / p)


def _hostport(sec: Section, key: str, text: Any) -> tuple[str, int]:
    host, sep, port = str(text).rpartition(":") if isinstance(text, str) else ("", "", "")
    # the link is IPv4 (AF_INET): a bracketed or bare IPv6 address is refused here,
    # not at the first send
    if (not sep or not host or ":" in host or "[" in host or not port.isdigit()
            or not 0 < int(port) < 65536):
        raise ConfigError(sec.path, key, f"expected 'HOST:PORT' with an IPv4 address or "
                          f"host name and PORT 1..65535, got {text!r}")
    return host, int(port)


def load_onboard_profile(cfg: Section) -> OnboardProfile:
    """The ``onboard:`` section of a flight config (defaults when it has none).

    Relative paths are taken from the flight config's folder; ``hal_config``
    may also be a name under ``config/hal/``. The link config (``link.config``,
    default ``config/link.yaml``) is loaded and checked with the profile's
    ``bind_port``, ``gcs`` (``HOST:PORT`` strings, replacing its endpoints) and
    ``signing_key`` (a key file, replacing ``link.signing.key_file``).

    Raises
    ------
    ConfigError
        Names the file and the key (``onboard.link.gcs[0]``, ...).
    """
    path = Path(cfg.path)
    sec = cfg.section("onboard", required=False)
    sec.only(ONBOARD_KEYS)
    hal_cfg: str | Path | None = None
    if sec.has("hal_config"):
        v = sec.str("hal_config")
        if not v:
            raise ConfigError(path, "onboard.hal_config", "expected a name or a file")
        hal_cfg = v if "/" not in v and not v.endswith((".yaml", ".yml")) else \
            _profile_path(path, v)
        try:
            hal_cfg = resolve_config(hal_cfg, "hal")
        except ConfigError:
            raise ConfigError(path, "onboard.hal_config", f"no such HAL config {v!r}") \
                from None
    log_dir = _profile_path(path, sec.str("log_dir")) if sec.has("log_dir") else None
    pre = sec.section("preflight", required=False)
    pre.only(ONBOARD_PREFLIGHT_KEYS)
    link = None
    if sec.has("link"):
        link = _load_profile_link(path, sec.section("link"))
    return OnboardProfile(source=str(path), hal_config=hal_cfg, log_dir=log_dir, link=link,
                          nav_wait_s=pre.float("nav_wait_s", 2.0, positive=True),
                          gcs_wait_s=pre.float("gcs_wait_s", 5.0, positive=True))


def _load_profile_link(path: Path, sec: Section) -> Any:
    from flightsw.link.service import Endpoint, load_link_config
    from flightsw.link.signing import KeyFileError

    sec.only(ONBOARD_LINK_KEYS)
    link_path = None
    if sec.has("config"):
        link_path = _profile_path(path, sec.str("config"))
        if not link_path.is_file():
            raise ConfigError(path, "onboard.link.config", f"no such file {link_path}")
    key = sec.data.get("signing_key")
    if key is not None:
        key = str(_profile_path(path, sec.str("signing_key")))
    try:
        lcfg = load_link_config(link_path, signing_key=key)
    except KeyFileError as exc:
        raise ConfigError(path, "onboard.link.signing_key", str(exc)) from None
    if sec.has("bind_port"):
        port = sec.int("bind_port", min=0)
        if port > 65535:
            raise ConfigError(path, "onboard.link.bind_port", f"must be <= 65535, got {port}")
        lcfg = replace(lcfg, bind_port=port)
    if sec.has("gcs"):
        raw = sec.data["gcs"]
        if not isinstance(raw, list) or not raw:
            raise ConfigError(path, "onboard.link.gcs", f"expected a list of 'HOST:PORT', "
                              f"got {raw!r}")
        eps = [_hostport(sec, f"onboard.link.gcs[{i}]", t) for i, t in enumerate(raw)]
        lcfg = replace(lcfg, endpoints=tuple(Endpoint(f"gcs{i}", h, p)
                                             for i, (h, p) in enumerate(eps)))
    return lcfg


class Plan(FlightPlan):
    """Everything checked before anything starts: :class:`FlightPlan` (with the flight
    config's onboard profile), then the built gain schedule (``schedule=False``: not
    loaded, the preflight checks it as an item of its own)."""

    def __init__(self, a: Any, schedule: bool = True, create_out: bool = True):
        self.create_out = create_out
        super().__init__(a)
        self.schedule_path, self.schedule = _load_schedule(a, self.airframe) if schedule \
            else (None, None)
        self.duration = a.duration
        self.port = a.port
        self.onboard = self.binding in ONBOARD_BINDINGS
        self.link_cfg = None if getattr(a, "no_link", False) else self.profile.link

    def check_binding(self, a: Any) -> None:
        if a.port is not None and self.binding != "sitl":
            raise UsageError(f"--port is for hal: sitl; {self.cfg.path} has hal: "
                             f"{self.binding}")
        if a.duration is not None and self.binding in ONBOARD_BINDINGS:
            raise UsageError(f"--duration is not for hal: {self.binding} ({self.cfg.path}): "
                             "the onboard flight software runs until stopped")
        self.profile = load_onboard_profile(self.cfg)
        if getattr(a, "arm", "start") == "ground":
            if self.profile.link is None:
                raise UsageError(f"--arm ground: the ground station arms over the ground "
                                 f"link, and {self.cfg.path} has no onboard.link")
            if getattr(a, "no_link", False):
                raise UsageError("--arm ground: the ground station arms over the ground "
                                 "link; not with --no-link")
        if a.out is None:  # the profile's log folder is the default of --out
            a.out = str(self.profile.log_dir) if self.profile.log_dir is not None else \
                "out/run"

    def load_hal_config(self) -> Any:
        if self.binding == "sitl":
            from flightsw.hal.config import load_sitl_config

            return load_sitl_config(self.profile.hal_config or "sitl")
        from flightsw.hal.config import load_hardware_config

        return load_hardware_config(self.profile.hal_config or "hardware")


def schedule_path_for(config: str, schedule: str | None) -> Path:
    """The gain schedule ``flightsw run`` loads: ``--schedule``, else the flight config's
    ``schedule_file``, else ``out/schedule/NAME.npz``, else the one an onboard install
    carries (``flightsw/data/schedule.npz``)."""
    from flightsw.control import artifact as art

    if schedule:
        return Path(schedule)
    path = art.default_schedule_path(config)
    if not path.exists():
        installed = art.installed_schedule_path()
        if installed is not None and not _names_schedule_file(config):
            return installed
    return path


def _names_schedule_file(config: str) -> bool:
    from flightsw.control import artifact as art

    return "schedule_file" in art._read_yaml(art.flight_config_path(config))


def _load_schedule(a: Any, airframe: Any) -> tuple[Path, Any]:
    """The built gain schedule for this flight config, checked against its inputs, and
    the envelope check's lift table against the tables the schedule was designed on
    (an onboard install's lift extract stands in for tables that are not there: it
    must be cut from the same ones)."""
    from flightsw.control import artifact as art

    config = a.config
    try:
        path = schedule_path_for(config, a.schedule)
    except ValueError as exc:  # a bad schedule_file key: names the file and the key
        raise UsageError(str(exc)) from None
    if not path.exists():
        raise UsageError(f"no gain schedule at {path}; build it with: "
                         f"{art.rebuild_command(config, path)}")
    try:
        loaded = art.load_schedule_artifact(path, art.flight_schedule_spec(config).expect())
    except ValueError as exc:  # ScheduleError: one line with the rebuild command
        raise UsageError(str(exc)) from None
    from flightsw.preflight import check_airframe_lift

    lift = check_airframe_lift(airframe, loaded.provenance)
    if not lift.ok:
        raise UsageError(f"envelope check: {lift.detail}")
    return path, loaded.schedule


def _start_link(app: Any, hal: Any, plan: Plan, progress: Progress) -> Any:
    """The ground link of the profile (``onboard.link``), its heartbeat watched by the
    vehicle's ``link_lost`` failsafe source, as ``flightsw sitl`` runs it."""
    from flightsw.link.runner import LinkRunner
    from flightsw.vehicle_port import HeartbeatAge

    link = LinkRunner(app, hal, plan.link_cfg)
    age = HeartbeatAge(link.service, hal, time.monotonic)
    link.after_poll.append(age.observe)
    app.watch_ground_link(age)
    progress.say(f"ground link on udp {link.address_text}; sending to {link.endpoints_text}"
                 f"{' (signed)' if plan.link_cfg.signing.enabled else ''}")
    return link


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
    a = build_parser().parse_args(argv)
    if a.dry_run:
        return dry_run(a)
    return launcher_main(NAME, build_parser, Plan, _run, argv)


def dry_run(a: Any, *, open_bus: Any = None, pwm_root: str | Path | None = None,
            stream: Any = None) -> int:
    """``flightsw run --dry-run``: the configs, the schedule, then the hardware
    interfaces without moving a surface (:func:`flightsw.preflight.interface_checks`);
    one PASS/FAIL line per item on stdout.

    Returns 0 when every item passed, 2 when a config is refused (nothing is
    opened then: a broken channel map is refused before any output), 1 when
    another item failed. ``open_bus``, ``pwm_root``: the I2C bus opener and the
    sysfs root to use instead of the real ones (tests).
    """
    from flightsw.launch import EXIT_USAGE
    from flightsw.preflight import Check, check_schedule, interface_checks, print_check

    checks = []

    def add(c: Any) -> None:
        checks.append(c)
        print_check(c, stream)

    try:
        plan = Plan(a, schedule=False, create_out=False)  # a dry run writes nothing
    except (ConfigError, UsageError) as exc:
        add(Check("config", False, str(exc)))
        print(f"{NAME}: dry run: FAIL (the config is refused; nothing was opened)",
              file=stream or sys.stdout, flush=True)
        return EXIT_USAGE
    add(Check("config", True, f"{plan.cfg.path}: hal {plan.binding} ({plan.hal_cfg.source}), "
              f"mission '{plan.mission.name}', out {plan.out}"))
    try:
        path = schedule_path_for(a.config, a.schedule)
        add(check_schedule(path, a.config)[0])
    except ValueError as exc:
        add(Check("schedule", False, str(exc)))
    for c in interface_checks(plan, open_bus=open_bus, pwm_root=pwm_root):
        add(c)
    bad = [c.name for c in checks if not c.ok]
    verdict = (f"FAIL ({len(bad)} of {len(checks)} items: {', '.join(bad)})" if bad
               else f"PASS ({len(checks)} items; no output was written)")
    print(f"{NAME}: dry run: {verdict}", file=stream or sys.stdout, flush=True)
    return 1 if bad else 0


def _run(a: Any, plan: Plan, progress: Progress, wall0: float) -> int:
    from flightsw.executive import Executive
    from flightsw.hal.base import HalError
    from flightsw.vehicle import FlightApp

    hal = app = exe = stats = link = None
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
            if plan.link_cfg is not None:
                link = _start_link(app, hal, plan, progress)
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
            if link is not None:
                link.bind(exe)
            if a.arm == "ground":
                refused = None  # standby until the ground station arms (pre-arm checks then)
                progress.say("standby, outputs safe: the ground station arms over the link "
                             "(pre-arm checks apply)")
            else:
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
            try:
                if link is not None:
                    link.close()
            finally:
                closed = close_flight(app, hal)
    if error is not None:
        print(f"{NAME}: {error[1]}", file=sys.stderr)
        return error[0]
    if stats is None and exe is not None and run_wall0 is not None:
        stats = exe.stats()
    summary, log_error = _summary(plan, app, stats or {}, closed, sig.name, refused, wall0,
                                  run_wall0)
    summary["link"] = link.summary() if link is not None else None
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
