"""``python -m flightsw preflight --config FILE``: is this aircraft ready to start?

One PASS/FAIL line per item, exit 0 only when every item passes:

========================  ================================================================
``config``                every config ``flightsw run`` reads, checked as it checks them
                          (flight config and its onboard profile, airframe, mission against
                          the envelope, vehicle, executive, flight log, HAL, ground link),
                          and the log folder writable
``schedule``              the built gain schedule loaded, fresh, built for this flight
                          config (its airframe, arch, weights, grid, dt)
``schedule_stable``       every design point's closed loop stable (the pre-arm limit)
``lift_table``            the envelope check's lift table cut from the aero tables the
                          schedule was designed on
``i2c``                   the PCA9685 answers on its bus (registers read, nothing written)
``pwm:<actuator>``        each PWM sysfs chip and channel there and writable
``nav_port``              the nav device opens, or the nav UDP port is free
``nav_fresh``             nav frames arrive, valid, newer than the pre-arm age limit
``nav_envelope``          the nav sample inside the envelope, as the vehicle's nav gate
                          judges it (``config/vehicle.yaml`` ``navgate:``, ``envelope:``)
``ground_link``           a ground station's HEARTBEAT heard on the link's port (signed when
                          signing is on) within ``onboard.preflight.gcs_wait_s``
========================  ================================================================

The preflight opens the interfaces the flight software opens, so it runs
while the flight software is stopped (``systemctl stop src-flightsw``); it
never writes an output. ``flightsw run --dry-run`` runs the items up to
``nav_port`` (:func:`interface_checks`).

Each item is a function returning a :class:`~flightsw.prearm.Check`
``(name, ok, detail)``; the pure ones take what was read, the others take the
bus, the sysfs root and the sockets as arguments, so every item is
unit-tested against fakes (tests/flightsw/test_preflight.py). docs/deploy.md.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.launch import EXIT_USAGE, Parser, UsageError, command_name
from flightsw.prearm import Check
from src_common.config import ConfigError

NAME = "flightsw preflight"
EXIT_FAILED = 1

#: PCA9685 registers read by the probe (datasheet 7.3): MODE1 and PRE_SCALE
PCA_MODE1, PCA_PRESCALE = 0x00, 0xFE
PCA_SLEEP = 0x10
#: how often the preflight says HEARTBEAT to the ground stations while it listens, s
HEARTBEAT_PERIOD_S = 1.0


# ----------------------------------------------------------------------- items


def check_schedule(path: Path | None, config: str) -> tuple[Check, Any]:
    """The schedule file loaded fresh for ``config`` (``(check, LoadedSchedule or None)``)."""
    from flightsw.control import artifact as art

    name = "schedule"
    if path is None or not Path(path).is_file():
        return Check(name, False, f"no gain schedule at {path}; build it with: "
                     f"{art.rebuild_command(config, path)}"), None
    try:
        loaded = art.load_schedule_artifact(path, art.flight_schedule_spec(config).expect())
    except ValueError as exc:
        return Check(name, False, str(exc)), None
    prov = loaded.provenance
    spec = prov.spec
    absent = f"; not present here: {', '.join(loaded.unchecked)}" if loaded.unchecked else ""
    return Check(name, True, f"{path}: fresh, key {prov.key[:12]}, built for airframe "
                 f"{prov.airframe_name}, {spec.arch}, weights {spec.weights}, "
                 f"{len(spec.alts)}x{len(spec.machs)} points{absent}"), loaded


def check_schedule_stable(schedule: Any, max_cl_real: float) -> Check:
    """Every design point's largest closed-loop real part below ``max_cl_real`` (1/s)."""
    name = "schedule_stable"
    cl = np.asarray(getattr(schedule, "max_cl_real", np.zeros(0)), float)
    if cl.size == 0:
        return Check(name, False, "the schedule has no closed-loop stability data; rebuild it")
    worst = float(np.nanmax(cl)) if np.all(np.isfinite(cl)) else math.nan
    if not worst < max_cl_real:
        i, j = np.unravel_index(int(np.nanargmax(np.where(np.isfinite(cl), cl, np.inf))),
                                cl.shape)
        return Check(name, False, f"design point {schedule.alts[i]:.0f} m, Mach "
                     f"{schedule.machs[j]:.3f} not stable: max real part {cl[i, j]:.3g} 1/s "
                     f"(limit {max_cl_real:.3g})")
    return Check(name, True, f"{cl.size} design points, largest closed-loop real part "
                 f"{worst:.3g} 1/s (limit {max_cl_real:.3g})")


def check_lift_table(lift_path: str, lift_sha: str | None, schedule_tables_sha: str | None
                     ) -> Check:
    """The mission check's lift table comes from the tables the schedule was designed on.

    ``lift_sha``: the sha256 of the full tables (an onboard lift extract records
    the tables it was cut from); ``schedule_tables_sha``: the schedule's
    ``aero_tables`` input.
    """
    name = "lift_table"
    if lift_sha is None or schedule_tables_sha is None:
        return Check(name, False, f"{lift_path}: cannot tell which aero tables it is from")
    if lift_sha != schedule_tables_sha:
        return Check(name, False, f"{lift_path}: from aero tables {lift_sha[:12]}, the "
                     f"schedule was designed on {schedule_tables_sha[:12]}")
    return Check(name, True, f"{lift_path}: the schedule's aero tables ({lift_sha[:12]})")


def check_airframe_lift(airframe: Any, provenance: Any) -> Check:
    """:func:`check_lift_table` for the lift table the airframe's envelope check reads
    (:meth:`LiftTable.for_airframe`: on an onboard install, the packed extract stands
    in for tables that are not there) against the schedule's provenance."""
    from flightsw.mission_check import LiftTable

    lift = LiftTable.for_airframe(airframe)
    sha = lift.source_sha256
    if sha is None:
        from flightsw.control.artifact import sha256_file

        sha = sha256_file(Path(lift.path))
    return check_lift_table(lift.path, sha, provenance.inputs.get("aero_tables"))


def _bus_name(bus: int) -> str:
    return f"/dev/i2c-{bus}"


def check_i2c(hw: Any, open_bus: Callable[[int], Any] | None = None) -> Check:
    """The PCA9685 answers on its I2C bus: MODE1 and PRE_SCALE read, nothing written.

    A read changes nothing on the chip (no output is enabled, no oscillator
    woken); the detail says whether the chip is asleep (outputs off: its
    power-on state) or awake (pulses as last set: something drives it).
    """
    from flightsw.hal.base import HalError

    name = "i2c"
    if open_bus is None:
        from flightsw.hal.hardware import open_i2c_bus as open_bus
    where = f"PCA9685 at 0x{hw.pca_address:02x} on {_bus_name(hw.i2c_bus)}"
    try:
        bus = open_bus(hw.i2c_bus)
    except (OSError, HalError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        return Check(name, False, f"cannot open {_bus_name(hw.i2c_bus)}: {why}")
    try:
        mode1 = int(bus.read_byte_data(hw.pca_address, PCA_MODE1))
        pre = int(bus.read_byte_data(hw.pca_address, PCA_PRESCALE))
    except OSError as exc:
        return Check(name, False, f"{where}: no answer ({exc.strerror or exc})")
    finally:
        close = getattr(bus, "close", None)
        if close is not None:
            close()
    state = ("asleep, outputs off" if mode1 & PCA_SLEEP
             else "awake: pulses as last set (is the flight software running?)")
    freq = hw.pca_oscillator_hz / (4096.0 * (pre + 1)) if pre >= 3 else math.nan
    return Check(name, True, f"{where} answers: MODE1 0x{mode1:02x} ({state}), prescale "
                 f"{pre} ({freq:.0f} Hz); nothing written")


def check_pwm_channel(ch: Any, root: str | Path) -> Check:
    """A PWM sysfs channel's chip there, the channel within ``npwm``, and its attributes
    (or the chip's ``export``, before the flight software exports it) writable.
    Nothing is written (no export, no enable)."""
    name = f"pwm:{ch.name}"
    chip = Path(root) / f"pwmchip{ch.chip}"
    if not chip.is_dir():
        return Check(name, False, f"no PWM chip {chip}")
    npwm = chip / "npwm"
    if npwm.is_file():
        try:
            n = int(npwm.read_text().strip())
        except (OSError, ValueError):
            n = None
        if n is not None and ch.channel >= n:
            return Check(name, False, f"{chip} has {n} channels (npwm); channel {ch.channel} "
                         "is not one")
    d = chip / f"pwm{ch.channel}"
    if d.is_dir():
        missing = [a for a in ("period", "duty_cycle", "enable") if not (d / a).is_file()]
        if missing:
            return Check(name, False, f"{d}: no {', '.join(missing)}")
        locked = [a for a in ("period", "duty_cycle", "enable")
                  if not os.access(d / a, os.W_OK)]
        if locked:
            return Check(name, False, f"{d}: {', '.join(locked)} not writable by this user")
        return Check(name, True, f"{d} present and writable")
    export = chip / "export"
    if not export.is_file() or not os.access(export, os.W_OK):
        return Check(name, False, f"{d} not exported and {export} not writable")
    return Check(name, True, f"{chip} present, pwm{ch.channel} to be exported at start "
                 f"({export} writable)")


def _nav_link(nav: Any) -> tuple[str, str, str, int]:
    """(kind, serial device, UDP host, UDP port) of the nav input; kind ``serial`` or
    ``udp``, the MAVLink nav source's ``nav.mavlink.link`` for ``transport: mavlink``."""
    if nav.transport == "mavlink" and getattr(nav, "mavlink", None) is not None:
        m = nav.mavlink
        return m.link, m.device, m.bind_host, m.udp_port
    return nav.transport, nav.device, nav.bind_host, nav.udp_port


def _nav_where(nav: Any) -> str:
    kind, device, host, port = _nav_link(nav)
    what = "MAVLink " if nav.transport == "mavlink" else ""
    return f"{what}{device}" if kind == "serial" else f"{what}udp {host}:{port}"


def check_nav_port(nav: Any) -> Check:
    """The nav input can be opened: the serial device opens read-only (its settings
    untouched), or the UDP port is free to bind. Closed again at once. SRC-NAV
    frames (``transport: serial | udp``) or an autopilot's MAVLink
    (``transport: mavlink``, over ``nav.mavlink.link``)."""
    name = "nav_port"
    where = _nav_where(nav)
    kind, device, host, port = _nav_link(nav)
    if kind == "serial":
        try:
            fd = os.open(device, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY)
        except OSError as exc:
            return Check(name, False, f"{where}: cannot open ({exc.strerror})")
        os.close(fd)
        return Check(name, True, f"{where} opens")
    if kind == "udp":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            s.bind((host, port))
        except OSError as exc:
            return Check(name, False, f"{where}: cannot bind ({exc.strerror}; is the flight "
                         "software running?)")
        finally:
            s.close()
        return Check(name, True, f"{where} free")
    return Check(name, False, f"nav transport {nav.transport!r}: not checked by this version")


def interface_checks(plan: Any, *, open_bus: Callable[[int], Any] | None = None,
                     pwm_root: str | Path | None = None) -> list[Check]:
    """The hardware interfaces of ``plan``'s HAL config, without moving a surface: the
    I2C bus and PCA9685 (when a channel uses it), each PWM sysfs channel, the nav
    input. The dry run's and the preflight's hardware items."""
    if plan.binding != "hardware":
        return []
    hw = plan.hal_cfg
    out = []
    if any(c.backend == "pca9685" for c in hw.channels):
        out.append(check_i2c(hw, open_bus))
    root = pwm_root if pwm_root is not None else hw.pwm_root
    out += [check_pwm_channel(c, root) for c in hw.channels if c.backend == "pwm_sysfs"]
    out.append(check_nav_port(hw.nav))
    return out


def check_nav_fresh(frames: int, valid: bool, age_s: float, max_age_s: float,
                    where: str, wait_s: float) -> Check:
    """Nav frames arrived, the newest flagged valid and at most ``max_age_s`` old."""
    name = "nav_fresh"
    if frames == 0:
        return Check(name, False, f"no nav frame in {wait_s:g} s on {where}")
    if not valid:
        return Check(name, False, f"{where}: {frames} frames, the newest not valid (the INS "
                     "is not aligned, or reports no air data)")
    if not age_s <= max_age_s:
        return Check(name, False, f"{where}: newest frame {age_s:.3g} s old (limit "
                     f"{max_age_s:.3g} s)")
    return Check(name, True, f"{where}: {frames} frames in {wait_s:g} s, newest "
                 f"{age_s:.3g} s old")


def check_nav_envelope(nav: np.ndarray | None, valid: bool, age_s: float,
                       gate_cfg: Any) -> Check:
    """The nav sample as the vehicle's nav gate judges it: good and inside the envelope."""
    from flightsw.navgate import NavGate, NavStatus, envelope_names
    from src_common.state import NAV_ALPHA, NAV_ALT, NAV_MACH, NAV_X, PHI

    name = "nav_envelope"
    gate = NavGate(gate_cfg)
    st = gate.check(nav, 0.0, valid, age_s if nav is not None else math.inf)
    if nav is None or st not in (NavStatus.OK, NavStatus.OUT_OF_ENVELOPE):
        return Check(name, False, f"no usable nav sample (nav gate: {st.name.lower()})")
    deg = 180.0 / math.pi
    where = (f"Mach {nav[NAV_MACH]:.3f}, {nav[NAV_ALT]:.0f} m, alpha "
             f"{nav[NAV_ALPHA] * deg:.1f} deg, bank {nav[NAV_X][PHI] * deg:.1f} deg")
    if st == NavStatus.OUT_OF_ENVELOPE:
        return Check(name, False, f"{where}: outside the envelope "
                     f"({', '.join(envelope_names(gate.envelope_bits))}; "
                     f"{gate_cfg.envelope.source})")
    return Check(name, True, f"{where}: inside the envelope")


def check_ground_link(heard: tuple[str, int, int, float] | None, where: str, wait_s: float,
                      signed: bool, unsigned_seen: int = 0) -> Check:
    """A ground station's HEARTBEAT was heard: ``heard`` = (host, port, sysid, after s)."""
    name = "ground_link"
    if heard is None:
        extra = (f" ({unsigned_seen} unsigned or wrongly signed HEARTBEATs refused: signing "
                 "is on)" if unsigned_seen else "")
        return Check(name, False, f"no ground-station HEARTBEAT in {wait_s:g} s on "
                     f"{where}{extra}")
    host, port, sysid, after = heard
    return Check(name, True, f"HEARTBEAT from system {sysid} at {host}:{port} after "
                 f"{after:.1f} s on {where}{' (signed)' if signed else ''}")


# ------------------------------------------------------------------ listening


def read_nav(source: Any, wait_s: float, clock: Callable[[], float] = time.monotonic,
             sleep: Callable[[float], None] = time.sleep) -> tuple[np.ndarray | None, bool,
                                                                    float, int]:
    """Read SRC-NAV frames from ``source`` (``read_available()``) for ``wait_s`` at most:
    ``(nav vector or None, valid, age of the newest frame s, frames)``.

    The nav vector is filled as the hardware binding fills it
    (:class:`flightsw.hal.hardware.HardwareHal`). Stops early once a valid frame
    came and ``wait_s`` / 4 has passed (enough to see the stream's rate).
    """
    from flightsw.hal.hardware import NAV_STATUS_ALL, NavFrameParser
    from src_common.state import N_NAV, NAV_ALPHA, NAV_T, NAV_THRUST, NAV_X

    parser = NavFrameParser()
    nav = np.zeros(N_NAV)
    nav[NAV_THRUST] = math.nan
    t0 = clock()
    t_rx = -math.inf
    valid = False
    while True:
        data = source.read_available()
        now = clock()
        if data and parser.feed(data):
            nav[NAV_T] = parser.t_ins
            nav[NAV_X] = parser.x
            nav[NAV_ALPHA:NAV_ALPHA + 6] = parser.air
            valid = parser.status & NAV_STATUS_ALL == NAV_STATUS_ALL
            t_rx = now
        if now - t0 >= wait_s or (valid and now - t0 >= wait_s / 4):
            break
        sleep(0.005)
    if parser.frames == 0:
        return None, False, math.inf, 0
    return nav, valid, clock() - t_rx, parser.frames


def read_mavlink_nav(minput: Any, wait_s: float,
                     clock: Callable[[], float] = time.monotonic,
                     sleep: Callable[[float], None] = time.sleep
                     ) -> tuple[np.ndarray | None, bool, float, int]:
    """:func:`read_nav` for an autopilot's MAVLink stream (``transport: mavlink``):
    ``minput`` a :class:`flightsw.hal.mavlink_nav.MavlinkNavInput`, polled and its nav
    vector assembled as the hardware binding does; the count is of messages taken,
    the age that of the newest attitude."""
    from src_common.state import N_NAV

    nav = np.zeros(N_NAV)
    t0 = clock()
    taken = 0
    valid = False
    while True:
        t = clock() - t0
        taken += minput.poll(t)
        if taken:
            valid = bool(minput.nav.assemble(t, np.zeros(5), nav))
        if t >= wait_s or (valid and t >= wait_s / 4):
            break
        sleep(0.005)
    if taken == 0:
        return None, False, math.inf, 0
    t_att = float(getattr(minput.nav, "t_att", -math.inf))
    return nav, valid, (clock() - t0) - t_att, taken


def open_nav_source(nav: Any) -> Any:
    """The nav input (the hardware binding's classes): a byte source of SRC-NAV
    frames, or for ``transport: mavlink`` the MAVLink nav input."""
    from flightsw.hal.hardware import SerialByteSource, UdpByteSource

    if nav.transport == "mavlink":
        from flightsw.hal.mavlink_nav import open_mavlink_input

        return open_mavlink_input(nav.mavlink)
    if nav.transport == "serial":
        return SerialByteSource(nav.device, nav.baud)
    if nav.transport == "udp":
        return UdpByteSource(nav.bind_host, nav.udp_port)
    raise OSError(0, f"nav transport {nav.transport!r} not supported by this version")


def listen_for_gcs(link: Any, wait_s: float, clock: Callable[[], float] = time.monotonic,
                   sock: socket.socket | None = None
                   ) -> tuple[tuple[str, int, int, float] | None, int, str]:
    """Listen on the link's port for a ground station's HEARTBEAT for ``wait_s`` at most.

    Says HEARTBEAT (as this vehicle) to the link's endpoints every
    :data:`HEARTBEAT_PERIOD_S`, so a ground station that answers only a vehicle it
    has heard (QGroundControl) answers. With signing on, our HEARTBEATs are
    signed and only a correctly signed one counts. Returns ``(heard, refused,
    where)``: ``heard`` = (host, port, sysid, after s) or None; ``refused``: the
    HEARTBEATs not counted for their signature.

    Raises
    ------
    OSError
        The port cannot be bound (the flight software holds it?).
    """
    from pymavlink.dialects.v20 import common as mavlink2

    from flightsw.link import identity

    own = sock is None
    if own:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((link.bind_host, link.bind_port))
    host, port = sock.getsockname()[:2]
    where = f"udp {host}:{port}"
    mav = mavlink2.MAVLink(None, srcSystem=link.system_id, srcComponent=link.component_id)
    mav.robust_parsing = True
    signing = link.signing.enabled
    if signing:
        mav.signing.secret_key = link.signing.key
        mav.signing.link_id = link.signing.link_id
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
        mav.signing.allow_unsigned_callback = lambda _mav, _msgid: True
    refused = 0
    t0 = clock()
    next_hb = t0
    try:
        sock.settimeout(0.05)
        while True:
            now = clock()
            if now - t0 >= wait_s:
                return None, refused, where
            if now >= next_hb:
                hb = mav.heartbeat_encode(identity.VEHICLE_TYPE, identity.AUTOPILOT, 0, 0,
                                          mavlink2.MAV_STATE_STANDBY)
                buf = hb.pack(mav)
                for e in link.endpoints:
                    try:
                        sock.sendto(buf, (e.host, e.port))
                    except OSError:
                        pass  # an unreachable station is what the item reports
                next_hb = now + HEARTBEAT_PERIOD_S
            try:
                data, addr = sock.recvfrom(4096)
            except (TimeoutError, BlockingIOError, InterruptedError):
                continue
            except OSError:
                continue  # ICMP port unreachable from an endpoint not listening
            try:
                msgs = mav.parse_buffer(data) or []
            except mavlink2.MAVError:
                continue
            for m in msgs:
                if m.get_type() == "BAD_DATA":
                    # a wrong signature: pymavlink's robust parsing hands it back as
                    # BAD_DATA rather than raising
                    if signing and "signature" in str(getattr(m, "reason", "")).lower():
                        refused += 1
                    continue
                if m.get_type() != "HEARTBEAT" or m.type != mavlink2.MAV_TYPE_GCS:
                    continue
                if signing and not getattr(m, "_signed", False):
                    refused += 1
                    continue
                return (addr[0], addr[1], m.get_srcSystem(), clock() - t0), refused, where
    finally:
        if own:
            sock.close()


# ------------------------------------------------------------------- command


DESCRIPTION = """\
Check that this aircraft is ready to start, item by item, with the flight
software stopped (the preflight opens the interfaces it uses):

  config           every config flightsw run reads (and its onboard profile)
  schedule         the built gain schedule: fresh, built for this config
  schedule_stable  every design point's closed loop stable
  lift_table       the envelope check's lift table from the schedule's tables
  i2c, pwm:NAME    the servo outputs' bus and channels (nothing written)
  nav_port         the nav device or port opens
  nav_fresh        nav frames arrive, valid and fresh
  nav_envelope     the nav sample inside the envelope (the vehicle's nav gate)
  ground_link      a ground station's HEARTBEAT heard on the link's port

One PASS/FAIL line per item."""

EPILOG = """\
examples:
  sudo systemctl stop src-flightsw
  {cmd} preflight --config /etc/src-flightsw/onboard.yaml

exit codes: 0 every item passed; 1 an item failed; 2 a bad argument."""


def build_parser(prog: str | None = None) -> Parser:
    """The arguments of ``flightsw preflight``."""
    cmd = command_name()
    ap = Parser(prog=prog or f"{cmd} preflight", description=DESCRIPTION,
                epilog=EPILOG.format(cmd=cmd))
    ap.add_argument("--config", required=True, metavar="NAME|FILE",
                    help="flight config: config/flight/NAME.yaml or a file")
    ap.add_argument("--schedule", default=None, metavar="FILE",
                    help="the built gain schedule (default: as flightsw run finds it)")
    ap.add_argument("--mission", default=None, metavar="NAME|FILE",
                    help="mission (default: the config's)")
    ap.add_argument("--nav-wait", type=float, default=None, metavar="S",
                    help="listen this long for nav frames (default: the profile's "
                         "onboard.preflight.nav_wait_s, 2 s)")
    ap.add_argument("--gcs-wait", type=float, default=None, metavar="S",
                    help="listen this long for a ground station (default: the profile's "
                         "onboard.preflight.gcs_wait_s, 5 s)")
    ap.add_argument("--no-link", action="store_true",
                    help="leave the ground_link item out (a flight without a ground link)")
    return ap


def print_check(c: Check, stream: Any = None) -> None:
    """``PASS name  detail`` (or FAIL), one line."""
    print(f"{'PASS' if c.ok else 'FAIL'} {c.name:<16s} {c.detail}", file=stream or sys.stdout,
          flush=True)


def _plan_args(a: Any) -> Any:
    from flightsw import app

    argv = ["--config", a.config, "--progress", "0"]
    if a.mission:
        argv += ["--mission", a.mission]
    return app.build_parser().parse_args(argv)


def config_check(a: Any) -> tuple[Check, Any]:
    """``config``: :class:`flightsw.app.Plan` without the schedule (its own item)."""
    from flightsw import app

    try:
        plan = app.Plan(_plan_args(a), schedule=False)
    except (ConfigError, UsageError) as exc:
        return Check("config", False, str(exc)), None
    link = "no ground link" if plan.link_cfg is None else (
        f"ground link on udp {plan.link_cfg.bind_host}:{plan.link_cfg.bind_port}")
    return Check("config", True, f"{plan.cfg.path}: hal {plan.binding} "
                 f"({plan.hal_cfg.source}), mission '{plan.mission.name}', log to "
                 f"{plan.out}, {link}"), plan


def run_checks(a: Any, *, open_bus: Callable[[int], Any] | None = None,
               pwm_root: str | Path | None = None,
               nav_source: Any = None, gcs_sock: socket.socket | None = None,
               report: Callable[[Check], None] = print_check) -> list[Check]:
    """Every item in order, each reported as it completes (``report``); the list.

    ``open_bus``, ``pwm_root``, ``nav_source`` and ``gcs_sock`` replace the real
    I2C bus, sysfs root, nav input and link socket (tests)."""
    from flightsw import app

    out: list[Check] = []

    def add(c: Check) -> None:
        out.append(c)
        report(c)

    c, plan = config_check(a)
    add(c)
    if plan is None:
        return out
    path = None
    try:
        path = app.schedule_path_for(a.config, a.schedule)
    except ValueError as exc:
        add(Check("schedule", False, str(exc)))
    loaded = None
    if path is not None:
        c, loaded = check_schedule(path, a.config)
        add(c)
    if loaded is not None:
        add(check_schedule_stable(loaded.schedule, plan.vehicle.prearm.schedule_max_cl_real))
        add(check_airframe_lift(plan.airframe, loaded.provenance))
    for c in interface_checks(plan, open_bus=open_bus, pwm_root=pwm_root):
        add(c)
    if plan.binding == "hardware":
        _nav_items(plan, a, nav_source, add)
    if not a.no_link:
        add(_link_item(plan, a, gcs_sock))
    return out


def _wait(arg: float | None, default: float, what: str) -> float:
    if arg is None:
        return default
    if not (math.isfinite(arg) and arg > 0):
        raise UsageError(f"{what} {arg}: expected a finite number of seconds > 0")
    return arg


def _nav_items(plan: Any, a: Any, nav_source: Any, add: Callable[[Check], None]) -> None:
    nav_cfg = plan.hal_cfg.nav
    where = _nav_where(nav_cfg)
    wait_s = _wait(a.nav_wait, plan.profile.nav_wait_s, "--nav-wait")
    src = nav_source
    if src is None:
        try:
            src = open_nav_source(nav_cfg)
        except OSError as exc:
            add(Check("nav_fresh", False, f"{where}: cannot open ({exc.strerror or exc})"))
            add(Check("nav_envelope", False, "no nav input"))
            return
    try:
        if nav_cfg.transport == "mavlink":
            if not hasattr(src, "nav"):  # a raw transport given (tests): wrap it
                from flightsw.hal.mavlink_nav import open_mavlink_input

                src = open_mavlink_input(nav_cfg.mavlink, src)
            nav, valid, age, frames = read_mavlink_nav(src, wait_s)
        else:
            nav, valid, age, frames = read_nav(src, wait_s)
    finally:
        if nav_source is None:
            src.close()
    add(check_nav_fresh(frames, valid, age, plan.vehicle.prearm.nav_max_age_s, where, wait_s))
    add(check_nav_envelope(nav, valid, age, plan.vehicle.navgate))


def _link_item(plan: Any, a: Any, sock: socket.socket | None) -> Check:
    link = plan.link_cfg
    if link is None:
        return Check("ground_link", False, f"{plan.cfg.path}: no onboard.link section (no "
                     "ground link; --no-link leaves this item out)")
    wait_s = _wait(a.gcs_wait, plan.profile.gcs_wait_s, "--gcs-wait")
    try:
        heard, refused, where = listen_for_gcs(link, wait_s, sock=sock)
    except OSError as exc:
        return Check("ground_link", False, f"cannot bind udp {link.bind_host}:"
                     f"{link.bind_port} ({exc.strerror}; is the flight software running?)")
    return check_ground_link(heard, where, wait_s, link.signing.enabled, refused)


def summary_line(checks: Iterable[Check]) -> str:
    """``PASS (n items)`` or ``FAIL (k of n items: a, b)``."""
    checks = list(checks)
    bad = [c.name for c in checks if not c.ok]
    if bad:
        return f"FAIL ({len(bad)} of {len(checks)} items: {', '.join(bad)})"
    return f"PASS ({len(checks)} items)"


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``flightsw preflight``; 0 when every item passed, 1 when one
    failed, 2 for a bad argument."""
    a = build_parser().parse_args(argv)
    try:
        for arg, what in ((a.nav_wait, "--nav-wait"), (a.gcs_wait, "--gcs-wait")):
            _wait(arg, 1.0, what)  # checked before any item runs
        checks = run_checks(a)
    except UsageError as exc:
        print(f"{NAME}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    line = summary_line(checks)
    print(f"{NAME}: {line}", flush=True)
    return 0 if line.startswith("PASS") else EXIT_FAILED
