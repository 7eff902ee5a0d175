"""``python -m flightsw sitl``: the simulator as its own process, the flight software on SITL.

Checks every argument and config first, then builds the flight software
(:class:`flightsw.vehicle.FlightApp`), starts ``python -m sim serve`` on a free
loopback port, connects the SITL HAL, arms, flies the mission on the executive,
stops both and writes the summary, the log and plots. What a user sees of it
(help, progress, errors, signals, exit codes, the summary's fields) is
documented in docs/launchers.md.
"""

from __future__ import annotations

import gc
import math
import os
import select
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from flightsw.control.schedule import start_flap
from flightsw.failsafe import NAV_LOST
from flightsw.launch import (
    TURBULENCE_LEVELS,
    FlightPlan,
    FlightWatch,
    Interrupted,
    Parser,
    Progress,
    StopSignals,
    Unavailable,
    UsageError,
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
    seed,
    speed,
    start_error,
    write_summary,
)
from src_common.config import ConfigError

NAME = "flightsw sitl"
#: wall seconds to wait for the simulator's "listening" line (a cold numba cache
#: compiles the model first)
SERVER_START_TIMEOUT_S = 300.0

DESCRIPTION = """\
Fly the flight software against the simulated aircraft (software in the loop).

The simulator runs as its own process (python -m sim serve, on a free loopback
port). Every argument and config is checked first; then the flight software is
built (gain schedule, control chain), the simulator started, the link
connected, the aircraft armed and the mission flown. Into --out go:

  summary.json          the flight in figures (every field: docs/launchers.md)
  log/                  the flight log, every control tick (the folder is
                        config/flightlog.yaml's subdir); read it with
                        {cmd} log OUT [--json | --csv FILE]
  executive_stats.json  task times, slips, events of the executive
  sitl-*.png            plots made from the flight log (not with --no-plots)
  replay.html           the flight in 3D in a browser, offline (and replay.x3d;
                        not with --no-replay; docs/replay.md)
  index.html            the one file to open: links the summary, plots, replay

Lockstep (the default) steps the simulator once per control tick, as fast as
the machine allows; --realtime paces it on the wall clock.

Ctrl-C or SIGTERM ends the flight at once, in the air (a simulation ending is
not an aircraft lost; flightsw run on hal: hardware asks twice): the simulator
is stopped, and the summary and log are still written."""

EPILOG = """\
examples:
  {cmd} sitl --out out/sitl
  {cmd} sitl --mission config/missions/thesis_turn.yaml --turbulence light --seed 3
  {cmd} sitl --realtime --duration 60

exit codes: 0 flown; 1 a failsafe during the flight, the arm was refused, or the
flight log cannot be read back; 2 a bad argument, config or mission (nothing
was started); 3 the simulator did not start or went away; 130 stopped by
Ctrl-C, 143 by SIGTERM (summary and log written)."""


def _cpu_times() -> dict[int, tuple[int, int]]:
    """(idle, total) jiffies per CPU from /proc/stat ({} where unavailable)."""
    out = {}
    try:
        with open("/proc/stat") as f:
            for line in f:
                if line.startswith("cpu") and line[3].isdigit():
                    name, *vals = line.split()
                    v = [int(x) for x in vals]
                    out[int(name[3:])] = (v[3] + (v[4] if len(v) > 4 else 0), sum(v))
    except (OSError, ValueError, IndexError):
        return {}
    return out


def pick_cpu(window_s: float = 0.1) -> int | None:
    """The allowed CPU with the most idle time over ``window_s`` (None: no choice)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    allowed = sorted(os.sched_getaffinity(0))
    if len(allowed) < 2:
        return None
    a = _cpu_times()
    time.sleep(window_s)
    b = _cpu_times()
    best, best_idle = allowed[0], -1.0
    for c in allowed:
        if c in a and c in b and b[c][1] > a[c][1]:
            idle = (b[c][0] - a[c][0]) / (b[c][1] - a[c][1])
            if idle > best_idle:
                best, best_idle = c, idle
    return best


def _pin(args) -> set[int] | None:
    """Pin this process (and so the server it starts) to one CPU in lockstep.

    In lockstep the two processes take strict turns, so one CPU loses no
    parallelism, and each hand-over becomes a local context switch instead of
    a wake-up of the other CPU (costly on a VM, and at the mercy of whatever
    else runs there). Returns the previous affinity, to restore.
    """
    choice = args.cpu
    if choice == "none" or (choice == "auto" and args.realtime):
        return None
    if not hasattr(os, "sched_setaffinity"):
        return None
    before = os.sched_getaffinity(0)
    cpu = pick_cpu() if choice == "auto" else int(choice)
    if cpu is None:
        return None
    try:
        os.sched_setaffinity(0, {cpu})
    except OSError:
        return None
    return before


def _set_rt_priority(prio: int) -> str | None:
    """SCHED_FIFO at ``prio`` for this process (inherited by the server it starts).

    What flight software does on a Linux board (ArduPilot's main loop runs
    SCHED_FIFO): on a shared machine the 100 Hz loop then preempts ordinary
    processes instead of queueing behind them. Needs root or CAP_SYS_NICE;
    returns the reason when it could not be set (the run goes on without).
    """
    if prio <= 0:
        return None
    if not hasattr(os, "sched_setscheduler"):
        return "no sched_setscheduler on this platform"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
    except (OSError, PermissionError) as exc:
        return f"SCHED_FIFO {prio}: {exc}"
    return None


def _hold_dma_latency(us: int) -> int | None:
    """Hold a PM QoS CPU latency request of ``us`` microseconds for the run.

    Writing to /dev/cpu_dma_latency (and keeping it open) keeps idle CPUs out
    of the idle states slower to leave than ``us``: on a virtual machine with
    the haltpoll driver, 0 makes an idle vCPU poll instead of halting, so a
    timer wake-up is not delayed by the host (what cyclictest does). Costs
    host CPU while held; nothing in this machine's processes. Returns the fd
    (close it to release), or None when not possible.
    """
    if us < 0:
        return None
    try:
        import struct

        fd = os.open("/dev/cpu_dma_latency", os.O_WRONLY)
        os.write(fd, struct.pack("i", us))
        return fd
    except OSError as exc:
        print(f"flightsw sitl: /dev/cpu_dma_latency: {exc}", file=sys.stderr)
        return None


def build_parser(prog: str | None = None) -> Parser:
    """The arguments of ``flightsw sitl``."""
    from flightsw.executive import add_stats_argument

    cmd = command_name()
    ap = Parser(prog=prog or f"{cmd} sitl", description=DESCRIPTION.format(cmd=cmd),
                epilog=EPILOG.format(cmd=cmd))
    ap.add_argument("--config", default="sitl", metavar="NAME|FILE",
                    help="flight config: config/flight/NAME.yaml or a file (default: sitl)")
    ap.add_argument("--mission", default=None, metavar="NAME|FILE",
                    help="mission: config/missions/NAME.yaml or a file (default: the config's)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--lockstep", action="store_true", default=True,
                   help="step the simulator once per tick, as fast as possible (default)")
    g.add_argument("--realtime", action="store_true",
                   help="pace the simulator on the wall clock (times --speed)")
    ap.add_argument("--speed", type=speed, default=1.0, metavar="X",
                    help="real time: simulated seconds per wall second (default 1)")
    ap.add_argument("--duration", type=seconds, default=None, metavar="S",
                    help="simulated seconds to fly (default: the mission and 5 s of hold)")
    ap.add_argument("--turbulence", default="none", choices=TURBULENCE_LEVELS,
                    help="Dryden turbulence level (default: none)")
    ap.add_argument("--seed", type=seed, default=0, metavar="N",
                    help="turbulence seed, 0..4294967295 (default 0)")
    ap.add_argument("--freeze-nav-at", type=seconds, default=None, metavar="S",
                    help="fault injection: the simulator's nav output freezes at simulated "
                         "time S (a frozen INS); the nav gate's designed response follows "
                         "(docs/navgate.md)")
    ap.add_argument("--stuck", type=_stuck_arg, default=None, metavar="SURFACE[@T]",
                    help="fault injection: the simulator sticks SURFACE (rudder, elevon_left, "
                         "elevon_right, flap) at its position at T s (default: the start of "
                         "the mission's first turn or descent leg); the summary's 'stuck' "
                         "has the detection and the leg's metrics")
    ap.add_argument("--nav", default="sim", choices=("sim", "mavlink"),
                    help="where the flight software's nav comes from: sim (the simulator's "
                         "state, the default) or mavlink (the simulator plays a Pixhawk-class "
                         "autopilot and the nav comes through the MAVLink nav source, "
                         "docs/mavlink_nav.md)")
    ap.add_argument("--out", default="out/sitl", metavar="DIR",
                    help="folder for summary, log, statistics and plots (default: out/sitl)")
    ap.add_argument("--no-plots", action="store_true", help="do not draw the plots")
    ap.add_argument("--no-replay", action="store_true",
                    help="do not write the 3D replay (replay.html, replay.x3d)")
    ap.add_argument("--progress", type=float, default=10.0, metavar="S",
                    help="a progress line every S wall seconds while flying (0: none; "
                         "default 10)")
    ap.add_argument("--rt-priority", type=int_range(0, 99), default=0, metavar="N",
                    help="run both processes SCHED_FIFO at priority N (needs privileges; "
                         "0: normal scheduling, the default)")
    ap.add_argument("--cpu-dma-latency", type=int_range(-1, 100000), default=-1, metavar="US",
                    help="hold /dev/cpu_dma_latency at US microseconds during the run "
                         "(0: idle CPUs poll; -1: leave the system alone, the default)")
    ap.add_argument("--cpu", default="auto", metavar="auto|none|N",
                    help="pin both processes to one CPU: auto (the idlest, lockstep only; "
                         "the default), none, or a CPU number")
    ap.add_argument("--no-link", action="store_true",
                    help="no MAVLink ground link (by default the vehicle listens on "
                         "config/link.yaml's port and sends to its ground stations)")
    ap.add_argument("--link-port", type=int_range(0, 65535), default=None, metavar="N",
                    help="the ground link's local UDP port (0: any free port; default: "
                         "config/link.yaml's, 14580)")
    ap.add_argument("--signing-key", default=None, metavar="FILE",
                    help="MAVLink 2 signing: FILE holds the 32-byte secret key as 64 "
                         "hexadecimal characters; unsigned or wrongly signed commands, "
                         "mission and parameter writes are then refused (replaces "
                         "config/link.yaml's link.signing.key_file)")
    ap.add_argument("--gcs", action="append", default=None, metavar="HOST:PORT",
                    help="a ground station to send to from the start (repeatable; "
                         "replaces config/link.yaml's endpoints: QGroundControl on "
                         "127.0.0.1:14550, API clients on 127.0.0.1:14540)")
    add_stats_argument(ap)
    return ap


def _stuck_arg(text: str) -> tuple[str, float | None]:
    from flightsw.cli import _stuck_arg as parse

    return parse(text)


class Plan(FlightPlan):
    """Everything checked before anything starts (:class:`FlightPlan`; the HAL is SITL's)."""

    def __init__(self, a: Any):
        super().__init__(a)
        self.duration = a.duration if a.duration is not None else self.mission.duration_s + 5.0
        self.stuck = None  # (surface, simulated time s) for the simulator's --stuck
        if a.stuck is not None:
            from flightsw.scenario import default_stuck_time

            name, t = a.stuck
            self.stuck = (name, default_stuck_time(self.mission) if t is None else t)

    def check_arguments(self, a: Any) -> None:
        from flightsw.link.runner import check_link_arguments

        self.link_cfg = None if a.no_link else check_link_arguments(a)
        if a.cpu not in ("auto", "none"):
            allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") \
                else []
            if not a.cpu.isdigit() or (allowed and int(a.cpu) not in allowed):
                raise UsageError(f"--cpu {a.cpu}: expected auto, none or one of the CPUs "
                                 f"this process may use {allowed}")

    def load_hal_config(self) -> Any:
        from flightsw.hal.config import load_sitl_config

        return load_sitl_config()


def server_start_flap_deg(app: Any) -> float:
    """The flap (deg) the SITL simulator starts trimmed with: the schedule's flap trim
    at the mission's start (``sim serve --start-flap-deg``, which takes its radians;
    an in-process flight that is to match SITL bit for bit starts at
    ``math.radians`` of this)."""
    return math.degrees(start_flap(app.sched, app.mission))


def _spawn_server(a: Any, stuck: tuple[str, float] | None = None,
                  mavlink_port: int | None = None, start_flap_deg: float = 0.0
                  ) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "sim", "serve", "--port", "0",
           "--realtime" if a.realtime else "--lockstep", "--speed", repr(a.speed),
           "--turbulence", a.turbulence, "--seed", str(a.seed), "--idle-exit", "30"]
    if start_flap_deg:
        # the simulator starts trimmed with the design's flap (repr: the same float)
        cmd += ["--start-flap-deg", repr(start_flap_deg)]
    if mavlink_port is not None:
        cmd += ["--mavlink-nav", f"127.0.0.1:{mavlink_port}"]
    if stuck is not None:
        cmd += ["--stuck", f"{stuck[0]}@{stuck[1]!r}"]
    if a.freeze_nav_at is not None:
        cmd += ["--freeze-nav-at", repr(a.freeze_nav_at)]
    try:
        # Its own session: a Ctrl-C at the terminal reaches us only, and we
        # stop the flight before we stop the simulator (not both at once).
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True,
                                start_new_session=True)
    except OSError as exc:
        raise Unavailable(f"cannot start the simulator ({' '.join(cmd[:4])}): "
                          f"{exc.strerror}") from None


def _wait_listening(proc: subprocess.Popen, timeout_s: float) -> int:
    """The port from the server's first line ``listening HOST:PORT ...``."""
    t_end = time.monotonic() + timeout_s
    line = ""
    while time.monotonic() < t_end:
        r, _, _ = select.select([proc.stdout], [], [], 0.5)
        if r:
            line = proc.stdout.readline()
            break
        if proc.poll() is not None:
            break
    if not line.startswith("listening"):
        rc = proc.poll()
        if rc is None and time.monotonic() < t_end:  # its stdout closed: it is exiting
            try:
                rc = proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                rc = None
        why = (f"exited with code {rc} (its message is above)" if rc is not None
               else f"did not say it was listening within {timeout_s:.0f} s")
        raise Unavailable(f"the simulator (python -m sim serve) {why}")
    return int(line.split()[1].rsplit(":", 1)[1])


def _stop_server(proc: subprocess.Popen | None) -> int | None:
    if proc is None:
        return None
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    if proc.stdout is not None:
        proc.stdout.close()
    return proc.returncode


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flightsw sitl``; returns the exit status (docs/launchers.md)."""
    return launcher_main(NAME, build_parser, Plan, _fly, argv)


def _fly(a: Any, plan: Plan, progress: Progress, wall0: float) -> int:
    from flightsw.executive import Executive
    from flightsw.hal.base import HalError
    from flightsw.hal.sitl import SitlHal
    from flightsw.vehicle import FlightApp

    proc = hal = app = exe = stats = watch = link = None
    refused: str | None = None
    flight_wall0 = None
    error: tuple[int, str] | None = None
    sig = StopSignals()
    affinity = qos_fd = cpus = None
    rt_error = None
    with sig:
        try:
            affinity = _pin(a)
            qos_fd = _hold_dma_latency(a.cpu_dma_latency)
            rt_error = _set_rt_priority(a.rt_priority)
            if rt_error:
                progress.say(f"{rt_error}; normal scheduling")
            cpus = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
            # The port is the server's choice (set below): build (and warm up)
            # the flight software before the simulator starts, so nothing of
            # it runs on a failed build, and before connecting: in real time
            # the server starts stepping at our HELLO.
            hal = SitlHal(plan.hal_cfg, port=0, nav=a.nav)
            with progress.step("building the flight software (gain schedule, control chain)",
                               "flight software built"):
                app = FlightApp(hal, plan.cfg, plan.mission_arg, log_dir=plan.log_dir)
            with progress.step("warming up the control chain", "warmed up"):
                app.warm_up()
            if plan.link_cfg is not None:
                # before connecting: in real time the nav must be fresh at the arm
                from flightsw.link.runner import LinkRunner
                from flightsw.vehicle_port import HeartbeatAge

                link = LinkRunner(app, hal, plan.link_cfg)
                # the link_lost failsafe's input; in lockstep on the ground station's
                # (wall) clock, see HeartbeatAge
                age = HeartbeatAge(link.service, hal, time.monotonic)
                link.after_poll.append(age.observe)
                app.watch_ground_link(age)
                progress.say(f"ground link on udp {link.address_text}; sending to "
                             f"{link.endpoints_text}")
            with progress.step("starting the simulator", "simulator listening"):
                proc = _spawn_server(a, plan.stuck, hal.mavlink_port,
                                     server_start_flap_deg(app))
                port = _wait_listening(proc, SERVER_START_TIMEOUT_S)
            progress.say(f"simulator pid {proc.pid} on 127.0.0.1:{port}")
            hal.addr = (hal.addr[0], port)
            with progress.step("connecting to the simulator", "connected"):
                hal.connect()
            exe = Executive(hal, plan.exe_cfg)
            app.bind(exe)
            if link is not None:
                link.bind(exe)
            refused = engage(app)
            if refused is None:
                gc.collect()
                gc.freeze()  # start-up objects out of the collector's way during the flight
                sig.attach(exe.stop)  # a simulation: the first signal stops, in the air too
                progress.say(f"flying '{plan.mission.name}' for {plan.duration:.0f} s "
                             f"({'real time' if a.realtime else 'lockstep'}); Ctrl-C stops")
                flight_wall0 = time.monotonic()
                watch = FlightWatch(progress, hal.time_s, plan.duration, exe.stop,
                                    a.progress, proc, lambda: app.mode_name,
                                    nav_lost=lambda: bool(app.failsafe.active & NAV_LOST))
                with watch:
                    stats = exe.run(duration_s=plan.duration, stats_json=plan.stats_path)
                sig.detach()
            else:
                progress.say(f"arm refused: {refused}")
        except (Interrupted, Unavailable, HalError, ConfigError) as exc:
            error = start_error(exc, flight_wall0 is not None,
                                " (did the simulator start? its messages are above)")
        finally:
            flight_wall = time.monotonic() - flight_wall0 if flight_wall0 is not None else 0.0
            try:
                if link is not None:
                    link.close()
                closed = close_flight(app, hal)  # outputs to failsafe, as on any stop
            finally:
                sim_rc = _stop_server(proc)
                if affinity is not None:
                    os.sched_setaffinity(0, affinity)
                if qos_fd is not None:
                    os.close(qos_fd)
                if a.rt_priority > 0 and not rt_error:
                    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
                gc.unfreeze()
    if error is not None:
        print(f"{NAME}: {error[1]}", file=sys.stderr)
        return error[0]
    sim_exited = watch is not None and watch.sim_exit is not None
    stopped_by = sig.name or ("simulator exited" if sim_exited else None)
    if stats is None and flight_wall0 is not None:
        stats = exe.stats()
    summary, log_error = _summary(a, plan, app, hal, stats or {}, closed, stopped_by, refused,
                                  cpus, rt_error, qos_fd, wall0, flight_wall0, flight_wall,
                                  sim_rc, progress)
    summary["link"] = link.summary() if link is not None else None
    write_summary(plan.out, summary)
    progress.say(f"open {_write_index(plan, summary)} (summary, plots, 3D replay)")
    return exit_status(sig, summary, log_error, progress, plan.out,
                       sim_exited=stopped_by == "simulator exited")


def _summary(a: Any, plan: Plan, app: Any, hal: Any, stats: dict, closed: Any,
             stopped_by: str | None, refused: str | None, cpus: Any, rt_error: str | None,
             qos_fd: Any, wall0: float, flight_wall0: float | None, flight_wall: float,
             sim_rc: int | None, progress: Progress) -> tuple[dict[str, Any], str | None]:
    summary, log, log_error = flight_summary(app, plan.log_dir)
    summary.update(launcher_fields(app, plan, closed, stopped_by=stopped_by, refused=refused,
                                   wall0=wall0, run_wall0=flight_wall0))
    lockstep = not a.realtime
    exe = {**executive_fields(stats, lockstep, flight_wall),
           "sim_time_s": stats.get("sim_time_s", 0.0)}
    summary.update({
        "sitl_mode": "lockstep" if lockstep else "realtime",
        "realtime_factor": (exe["sim_time_s"] / exe["loop_wall_s"] if exe["loop_wall_s"] > 0
                            else None),
        "executive": exe,
        "hal": {"exchanges": hal.exchanges, "exchange_s": hal.exchange_s,
                "resends": hal.resends, "link_losses": hal.link_losses,
                # datagrams dropped: malformed, stale or replayed, not from the simulator
                "bad": hal.bad, "stale": hal.stale, "foreign": hal.foreign,
                "nav_source": hal.nav_source,
                "mavlink_nav": hal.mavlink.nav.stats() if hal.mavlink is not None else None},
        "simulator_exit_code": sim_rc,
        "cpus": cpus,
        "rt_priority": a.rt_priority if not rt_error else 0,
        "cpu_dma_latency_us": a.cpu_dma_latency if qos_fd is not None else None,
    })
    if plan.stuck is not None:
        summary["stuck"] = _stuck_summary(plan, app, log)
    if a.no_plots:
        summary["plots"] = "not drawn (--no-plots)"
    elif log is None or log["t"].size < 2:
        summary["plots"] = "not drawn: no flight log to draw from"
    else:
        try:
            from flightsw.plots import plot_flight

            with progress.step("drawing the plots", "plots drawn"):
                summary["plots"] = plot_flight(log, plan.out, "sitl",
                                               title=f"SITL: {app.mission.name}")
        except ImportError:
            summary["plots"] = "matplotlib not installed (pip install '.[plot]')"
    summary["replay"] = _replay(a, plan, log, progress)
    return finish_summary(summary, app), log_error


def _replay(a: Any, plan: Plan, log: dict | None, progress: Progress) -> dict[str, Any] | str:
    """The 3D replay of the flight (gcs_tools replay: one offline HTML file, and X3D)."""
    if a.no_replay:
        return "not written (--no-replay)"
    if log is None or log["t"].size < 2:
        return "not written: no flight log to replay"
    from gcs_tools.replay import ReplayError, write_replay

    html, x3d = plan.out / "replay.html", plan.out / "replay.x3d"
    try:
        with progress.step("writing the 3D replay", "3D replay written"):
            write_replay(plan.log_dir, html, x3d)
    except ReplayError as exc:
        return f"not written: {exc}"
    return {"html": html.name, "x3d": x3d.name}


def _write_index(plan: Plan, summary: dict[str, Any]) -> Path:
    """``index.html``: the one file to open after a flight (summary, plots, replay)."""
    from gcs_tools.replay import write_index

    plots = summary.get("plots")
    replay = summary.get("replay")
    return write_index(plan.out, plan.out / "summary.json",
                [plan.out / p for p in plots] if isinstance(plots, list) else [],
                plan.out / replay["html"] if isinstance(replay, dict) else None,
                plan.out / replay["x3d"] if isinstance(replay, dict) else None,
                title=f"SITL: {summary.get('mission', 'flight')}")


def _stuck_summary(plan: Plan, app: Any, log: dict | None) -> dict[str, Any]:
    """``--stuck``: where the surface stuck, when the flight software found it, and
    the stuck leg's metrics (:func:`flightsw.scenario.leg_metrics`) from the log."""
    import math

    from flightsw.control.stuck import surface_index
    from flightsw.scenario import leg_at, leg_metrics

    name, t0 = plan.stuck
    i = surface_index(name)
    chain = app.chain
    leg, _, t1 = leg_at(plan.mission, t0)
    found = bool(chain.stuck_mask & (1 << i))
    out: dict[str, Any] = {
        "surface": name, "at_s": t0, "leg": leg, "leg_kind": plan.mission.legs[leg].kind,
        "leg_end_s": t1, "detected": found,
        "detected_at_s": float(chain.stuck_t) if found else None,
        "position_deg": math.degrees(chain.stuck_positions[i]) if found else None,
        "reason": chain.stuck_reason}
    if log is not None and log["t"].size:
        lm = leg_metrics(app.af, log, t0, t1, app.dt)
        # in the air but not under control (as the scenarios judge it): banked off
        # the reference by more than the mission's bank limit; or terminated
        lost = bool(lm and lm["max_bank_error_deg"]
                    > math.degrees(plan.mission.limits.max_bank_rad))
        out["lost_control"] = lost
        out["terminated"] = app.mode_name == "terminate"
        out["leg_completed"] = bool(log["t"][-1] >= t1 - app.dt and not lost
                                    and not out["terminated"])
        out["leg_metrics"] = lm
    return out
