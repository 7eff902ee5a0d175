"""The flight application: the vehicle's tasks and their wiring over a HAL.

One application flies the in-process scenarios, SITL and the hardware: the
launchers (``flightsw sitl``, ``flightsw run``, ``flightsw scenario``) only
build a HAL, hand it to :class:`FlightApp` and run the executive, so every
flight goes through the same tick path. The control chain's tasks, in their
order every tick (``config/executive.yaml``):

``nav_input``
    read the HAL's nav vector and pass it through the nav gate
    (:mod:`flightsw.navgate`): valid, finite, fresh, inside the envelope. On
    a dropout the chain holds its last commands on a propagated state; after
    the gate's timeout its configured action is taken (``terminate``: the
    commander's termination set; ``hold_trim``: the scheduled trim);
``commander``
    apply the mode changes asked for since the last tick (arming, modes,
    failsafes: :mod:`flightsw.commander`) and re-anchor guidance and the
    controller on a change, so a change is bumpless and between ticks;
``guidance``
    the reference at mission time (or the hold reference);
``controller``
    the scheduled LQ demand;
``allocator``
    commands inside the limits;
``controller_update``
    the controller's servo and engine-lag models and its integrators, from
    what was commanded (each integrator held while its channel is unmet);
``actuator_output``
    the mode's outputs to the HAL, then the tick's record is published
    (:mod:`flightsw.record`): the one consistent snapshot that telemetry,
    the flight log and the ground link read.

Then at their own rates: ``telemetry`` (the latest record, for the link),
``flight_log`` (every record to the log, :mod:`flightsw.flightlog`) and
``health_report`` (the health word, :mod:`flightsw.health`; a task fault is a
failsafe source for the commander).

In ``standby`` the chain does not run: it is reset onto the measured
actuator positions at engagement, so arming is bumpless. ``terminate`` puts
the configured flight-termination output set on the outputs.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsw.commander import Commander, FailsafeAction, Mode, load_commander_config
from flightsw.failsafe import (
    LINK_LOST,
    NAV_LOST,
    SURFACE_STUCK,
    TASK_FAULT,
    FailsafeMachine,
    link_lost,
    load_failsafe_config,
    source_names,
)
from flightsw.guidance import FF_LEG
from flightsw.health import HealthMonitor, UnmetCounter, collect_inputs
from flightsw.navgate import NavGate, NavPhase
from flightsw.prearm import load_prearm_config, run_prearm
from flightsw.record import RecordRing, new_record
from src_common.config import Section
from src_common.state import N_NAV, NAV_ACT, NAV_ALT, NAV_MACH, NAV_T, NAV_VT, NAV_X
from src_common.surfaces import SURFACES, surface_limits


def parse_declared_stuck(data: dict, path: str | Path = "<dict>") -> tuple[tuple[str, float], ...]:
    """``stuck_surfaces.declared`` of a vehicle config: ``((surface, position_rad), ...)``."""
    from src_common.config import ConfigError

    sec = Section(data, path).section("stuck_surfaces")
    sec.only(("declared",))
    items = sec.data.get("declared")
    key = sec._key("declared")
    if not isinstance(items, list):
        raise ConfigError(path, key, f"expected a list of {{surface, position_deg}}, got "
                                     f"{items!r}")
    out = []
    for i, it in enumerate(items):
        k = f"{key}[{i}]"
        if not isinstance(it, dict) or set(it) != {"surface", "position_deg"}:
            raise ConfigError(path, k, f"expected {{surface: NAME, position_deg: X}}, got {it!r}")
        if it["surface"] not in SURFACES:
            raise ConfigError(path, f"{k}.surface", f"expected one of {SURFACES}, got "
                                                    f"{it['surface']!r}")
        if any(s == it["surface"] for s, _ in out):
            raise ConfigError(path, f"{k}.surface", f"{it['surface']} declared twice")
        v = it["position_deg"]
        try:
            finite = not isinstance(v, bool) and math.isfinite(float(v))
        except (TypeError, ValueError, OverflowError):
            finite = False
        if not isinstance(v, (int, float)) or not finite or abs(float(v)) > 90.0:
            raise ConfigError(path, f"{k}.position_deg", f"expected degrees within +-90, "
                                                         f"got {v!r}")
        out.append((it["surface"], float(v) * math.pi / 180.0))
    return tuple(out)


def load_executive_rate() -> float:
    """The executive's base rate (Hz): the control chain runs at it."""
    from flightsw.executive import load_executive_config

    return load_executive_config().base_rate_hz


@dataclass(frozen=True)
class VehicleSpec:
    """What the flight software is built from: airframe, control design, mission.

    Built from a flight config (:meth:`from_config`, ``config/flight/NAME.yaml``)
    or by a scenario.
    """

    airframe: str = "default"
    arch: str = "lq-alloc"
    weights: str = "ours"
    actuators: str = "realistic"
    schedule_alts: tuple[float, ...] = (5000.0,)
    schedule_machs: tuple[float, ...] = (0.45,)
    mission: str | Path = "default"
    resolve: bool = False

    @classmethod
    def from_config(cls, cfg: Section, mission: str | Path | None = None) -> VehicleSpec:
        """From a flight config section; ``mission`` overrides the config's."""
        from flightsw.control.schedule import ARCHS

        sch = cfg.section("schedule")
        return cls(
            airframe=cfg.str("airframe", "default"),
            arch=cfg.str("arch", "lq-alloc", choices=ARCHS),
            weights=cfg.str("weights", "ours"),
            actuators=cfg.str("actuators", "realistic", choices=("instant", "realistic")),
            schedule_alts=tuple(float(v) for v in sch.data.get("alt_m", [5000.0])),
            schedule_machs=tuple(float(v) for v in sch.data.get("mach", [0.45])),
            mission=mission or cfg.str("mission", "default"),
        )


class FlightApp:
    """The vehicle: its tasks over a HAL.

    Parameters
    ----------
    hal
        Any binding of :class:`flightsw.hal.base.Hal`.
    spec
        A :class:`VehicleSpec`, or a flight config :class:`Section` (then
        ``mission`` may override its mission).
    schedule
        A ready :class:`GainSchedule` (else built, or taken from the cache).
    log_dir
        Write the flight log there (``None``: no log file; the records are
        still published for the other readers).
    log_meta
        Extra header data for the flight log (run settings).
    """

    def __init__(self, hal, spec: VehicleSpec | Section, mission: str | Path | None = None,
                 schedule=None, log_dir: str | Path | None = None,
                 log_meta: dict | None = None):
        from flightsw.control.chain import ControlChain, trim_feedforward_for
        from flightsw.flightlog.config import load_flightlog_config
        from flightsw.guidance import load_mission
        from src_common.config import load_airframe

        if isinstance(spec, Section):
            spec = VehicleSpec.from_config(spec, mission)
        self.spec = spec
        self.hal = hal
        self.af = load_airframe(spec.airframe)
        self.arch = spec.arch
        self.dt = 1.0 / load_executive_rate()
        if schedule is None:
            from flightsw.control.artifact import schedule_for

            schedule = schedule_for(self.af, self.arch, spec.weights, spec.schedule_alts,
                                    spec.schedule_machs, self.dt, spec.actuators)
        self.sched = schedule
        self.mission = load_mission(spec.mission)
        self._trim_ff = trim_feedforward_for(self.arch)
        # the stuck-surface detector and the measured actuator feedback need measured
        # surface positions: off on a binding whose nav echoes the commands
        feedback = getattr(hal, "surface_feedback", True)
        self.chain = ControlChain(self.af, self.sched, self.mission, self._trim_ff,
                                  detect_stuck=None if feedback else False,
                                  surface_feedback=feedback)
        self._guide_ff = self.chain.guidance.ff  # guidance's feed-forward, updated in place
        from flightsw.commander import default_vehicle_config
        from src_common.config import load_yaml

        vpath = default_vehicle_config()
        lows, highs = surface_limits(self.af.actuators)
        for k, (surface, pos) in enumerate(parse_declared_stuck(load_yaml(vpath), vpath)):
            lo, hi = lows[SURFACES.index(surface)], highs[SURFACES.index(surface)]
            if not lo - 1e-9 <= pos <= hi + 1e-9:
                from src_common.config import ConfigError

                raise ConfigError(vpath, f"stuck_surfaces.declared[{k}].position_deg",
                                  f"{pos * 180 / math.pi:g} deg is outside the {surface}'s "
                                  f"travel {lo * 180 / math.pi:g}..{hi * 180 / math.pi:g} deg "
                                  f"({self.af.source})")
            try:
                self.chain.declare_stuck(surface, pos, 0.0)
            except ValueError as e:  # an architecture that cannot fly around it
                from src_common.config import ConfigError

                raise ConfigError(vpath, "stuck_surfaces.declared", str(e)) from None
        if spec.resolve:
            self.chain.enable_resolver(lockstep=bool(hal.lockstep))
        self.force_output = self.arch == "thesis-force"
        self.commander = Commander(load_commander_config())
        # the failsafe sources (flightsw.failsafe): evaluated by the commander
        # task every tick and by the health task (the chain's tasks do not run
        # while the chain is down); a non-blocking lock keeps one evaluator
        self.failsafe = FailsafeMachine(load_failsafe_config())
        self._fs_lock = threading.Lock()
        self._fs_level = FailsafeAction.NONE  # the level last handed to the commander
        self._fs_handled = 0  # sequence number of the last failsafe event acted on
        self._fs_timeout = self.failsafe.cfg.link_timeout_s
        self._link_watch = None  # heartbeat_age(t) of the ground link, once watched
        self._fs_nav_action = None  # the nav gate's action the nav_lost source was given
        #: the pre-arm checks pass, as the health task last judged them (telemetry's
        #: SYS_STATUS PREARM_CHECK bit: a ground station's "ready to arm")
        self.prearm_ok = False
        self.prearm_cfg = load_prearm_config()
        self.gate = NavGate()
        self.health = HealthMonitor()
        self.health_word = 0
        self.unmet_count = UnmetCounter()
        self._hold_trim = False  # the nav gate's hold_trim action is in force
        self.nav = np.zeros(N_NAV)
        # Mission time = the nav's own time stamp (simulated time since the
        # simulator's start) when the world is a simulation running on a wall
        # clock (real-time SITL): the server starts stepping at HELLO, before
        # our first tick, and drops the steps it could not make in time (a
        # paused host), which stops the world's clock; guidance must follow
        # that clock rather than run ahead on the wall clock. Lockstep and
        # hardware: HAL time. Decided at the first tick (the HAL learns its
        # mode from the server).
        self.mission_clock_nav = False
        self._clock_known = False
        self.mission_t0 = 0.0
        self.t_mission = 0.0
        self._mission_done_sent = False
        self._active = False  # the chain flies (mission or hold)
        # ground requests (flightsw.vehicle_port): the leg the next mission
        # start begins with, the leg offset of the mission flown (record's
        # `leg` counts the loaded mission's legs), the hold's targets
        self._start_leg = 0
        self._mission_cleared = False
        self._leg_offset = 0
        self._hold_alt: float | None = None
        self._hold_spd: float | None = None
        self._climb_rate = 0.0
        from flightsw.vehicle_port import load_ground_command_config

        # the rate of an envelope-protection climb or descent (flightsw.mission_check)
        self._protect_climb_rate = load_ground_command_config().climb_rate_m_s
        self._lq_maxima: dict[str, float] = {}  # Bryson maxima set by the ground
        self._weights = None  # the flown weight set, once asked for
        self.port = None  # the ground link's port, once attach_link() made it
        self.params = None
        self._status = self.commander.tick(0.0)
        # the tick's record, filled in place and published at the end of the tick
        flcfg = load_flightlog_config()
        self.log_cfg = flcfg
        self.ring = RecordRing(flcfg.ring_capacity)
        self.rec = new_record(self.ring.dtype)
        self._rec_writer = _RecordWriter(self.rec)
        self._tick = 0
        self._exe = None
        self.latest = new_record(self.ring.dtype)  # telemetry's copy of the newest record
        self._prearm_rec = new_record(self.ring.dtype)  # the health task's copy
        self.log_task = None
        if log_dir is not None:
            from flightsw.commander import MODE_NAMES
            from flightsw.flightlog.task import FlightLogTask
            from flightsw.flightlog.writer import FlightLogWriter

            meta = {"airframe": self.af.name, "arch": self.arch, "weights": spec.weights,
                    "actuators": spec.actuators, "mission": self.mission.name,
                    "mission_source": self.mission.source,
                    "schedule": dict(getattr(self.sched, "meta", {}) or {}),
                    "dt_s": self.dt}
            meta.update(log_meta or {})
            writer = FlightLogWriter(Path(log_dir), self.ring.dtype, meta=_jsonable(meta),
                                     rotate_bytes=flcfg.rotate_bytes,
                                     flush_interval_s=flcfg.flush_interval_s,
                                     fsync=flcfg.fsync, mode_names=MODE_NAMES,
                                     chunk_records=flcfg.chunk_records)
            self.log_task = FlightLogTask(self.ring, writer)

    # ------------------------------------------------------------ lifecycle
    def warm_up(self, ticks: int = 200) -> None:
        """Exercise a throwaway copy of the chain (lazy imports, compiled-code
        caches) so the first real ticks do not pay for it; the flight's own
        chain is untouched."""
        from flightsw.control.chain import ControlChain

        chain = ControlChain(self.af, self.sched, self.mission, self._trim_ff)
        nav = np.zeros(N_NAV)
        start = self.mission.start
        nav[NAV_ALT] = start["altitude_m"]
        nav[NAV_MACH] = 0.45
        nav[NAV_X][3] = self.mission.airspeed
        nav[NAV_X][2] = -start["altitude_m"]
        chain.reset(np.zeros(5))
        for k in range(ticks):
            chain.guide(k * self.dt)
            chain.compute(nav)
            chain.allocate_commands(self.dt)
            chain.advance(self.dt)
        chain.close()

    def prearm(self):
        """The pre-arm checks on the HAL's current nav and outputs (a report)."""
        hal = self.hal
        nav = hal.read_nav()
        return run_prearm(self.prearm_cfg, nav=nav, nav_valid=hal.nav_valid(),
                          nav_age_s=hal.nav_age_s(), schedule=self.sched,
                          outputs_present=True, outputs_faulted=hal.faulted,
                          fault_reason=hal.failsafe_reason if hal.faulted else "",
                          output_errors=hal.output_errors,
                          mission=self.mission if self.mission_loaded else None)

    def engage(self):
        """Arm through the commander (pre-arm checks first); returns its result.

        The mode it engages (mission, or hold) takes effect at the next tick.
        """
        return self.commander.arm(self.hal.time_s(), self.prearm())

    @property
    def mode(self) -> Mode:
        return self._status.mode

    @property
    def mode_name(self) -> str:
        from flightsw.commander import MODE_NAMES

        return MODE_NAMES[self._status.mode]

    def vehicle_summary(self) -> dict:
        """The commander's, the nav gate's and the health monitor's account of the
        flight (for a launcher's summary; formats strings: not per tick)."""
        from flightsw.commander import ACTION_NAMES, MODE_NAMES
        from flightsw.health import flag_names

        st = self.commander.state
        g = self.gate
        return {
            "commander": {"mode": MODE_NAMES[st.mode], "failsafe": ACTION_NAMES[st.failsafe],
                          "failsafe_reason": st.failsafe_reason or None,
                          "transitions": [str(tr) for tr in self.commander.history]},
            "failsafe": {"in_force": source_names(self.failsafe.active),
                         "action": ACTION_NAMES[self.failsafe.level],
                         "events": [str(e) for e in self.failsafe.events]},
            "nav_gate": {"dropouts": g.dropouts, "timeouts": g.timeouts,
                         "recoveries": g.recoveries, "rejected_samples": g.rejected,
                         "out_of_envelope_samples": g.out_of_envelope},
            "health": {"word": self.health_word, "flags": flag_names(self.health_word),
                       "events": [f"{e.t:.2f} s: {e.name} {'set' if e.set else 'cleared'}"
                                  f" ({e.detail})" for e in self.health.events]},
        }

    def on_reset(self) -> None:
        """The simulator was reset (or the link re-established as a new session):
        re-engage the current mode from the next nav sample."""
        self._active = False
        self._clock_known = False

    def close(self) -> None:
        """Stop the chain's helpers and close the flight log (after the executive)."""
        self.chain.close()
        if self.log_task is not None:
            self.log_task.close(self.hal.time_s())
            self.log_task = None

    # ------------------------------------------------------------ the tasks
    # Each takes the HAL time of the tick.
    def nav_input(self, t: float) -> None:
        hal = self.hal
        gate = self.gate
        gate.check(hal.read_nav(), t, hal.nav_valid(), hal.nav_age_s())
        self.nav[:] = gate.nav_for_control
        if self._hold_trim and gate.phase == NavPhase.OK:
            self._hold_trim = False  # good data again: the chain flies from here
        if not self._clock_known:
            self.mission_clock_nav = bool(getattr(self.hal, "world_time_from_nav", False)
                                          and not self.hal.lockstep)
            self._clock_known = True

    # ------------------------------------------------------------ failsafes
    def watch_ground_link(self, heartbeat_age) -> None:
        """The ``link_lost`` detector's input: ``heartbeat_age(t) -> s`` since the
        last ground-station heartbeat (``inf`` before the first); see
        :class:`flightsw.vehicle_port.HeartbeatAge`."""
        self._link_watch = heartbeat_age

    def failsafe_conditions(self, t: float) -> int:
        """The detectors' raw conditions now (:data:`flightsw.failsafe.SOURCES` bits)."""
        raw = 0
        lw = self._link_watch
        if lw is not None and link_lost(lw(t), self._fs_timeout):
            raw |= LINK_LOST
        gate = self.gate
        # armed (terminate too: a nav loss that ended in terminate stays in force)
        if self._status.armed and gate.phase == NavPhase.TIMEOUT:
            if gate.action is not self._fs_nav_action:  # the gate was replaced
                self._fs_nav_action = gate.action
                self.failsafe.set_action("nav_lost", FailsafeAction.TERMINATE
                                         if gate.action == "terminate" else FailsafeAction.HOLD)
            raw |= NAV_LOST
        exe = self._exe
        if exe is not None and not exe.chain_ok:
            raw |= TASK_FAULT
        if self.chain_stuck_mask():
            raw |= SURFACE_STUCK
        return raw

    def chain_stuck_mask(self) -> int:
        """Surfaces the allocator flies around as stuck (bit i: actuator i)."""
        return self.chain.stuck_mask

    def _failsafe_eval(self, t: float) -> None:
        if not self._fs_lock.acquire(blocking=False):
            return  # the other evaluator is at it (real time: health on its thread)
        try:
            if self.failsafe.update(t, self.failsafe_conditions(t), self._failsafe_detail):
                self._failsafe_changed(t)
        finally:
            self._fs_lock.release()

    def _failsafe_detail(self, name: str) -> str:
        """The detector's text for a source being set or cleared (off the tick path)."""
        if name == "link_lost":
            lw = self._link_watch
            age = lw(self.hal.time_s()) if lw is not None else float("inf")
            return f"no ground-station heartbeat for {age:.1f} s (timeout {self._fs_timeout:g} s)"
        if name == "nav_lost":
            hal = self.hal
            why = f"no good nav for {self.gate.dropout_s:.2f} s"
            if getattr(hal, "link_ok", True) is False:
                why += " (simulator link lost)"
            return why
        if name == "task_fault":
            exe = self._exe
            bad = [n for n, st in (exe.health().items() if exe is not None else ())
                   if st not in ("ok", "disabled", "unbound")]
            return "chain down: " + (", ".join(bad) or "isolated")
        if name == "surface_stuck":
            from src_common.state import ACT_NAMES

            m = self.chain_stuck_mask()
            return ", ".join(n for i, n in enumerate(ACT_NAMES) if m >> i & 1)
        return ""

    def _failsafe_changed(self, t: float) -> None:
        """Sources set or cleared: hand the new level to the commander (between ticks)."""
        fs = self.failsafe
        com = self.commander
        level = fs.level
        for ev in fs.events_since(self._fs_handled):
            self._fs_handled = ev.seq
            if (ev.source == "nav_lost" and ev.set and self.gate.action != "terminate"
                    and self.gate.phase != NavPhase.OK):
                # hold_trim: surfaces and throttle to the scheduled trim until good
                # data return, then hold from where the aircraft is
                self._hold_trim = True
        if level > self._fs_level:
            com.failsafe(t, level, fs.reason())
        elif level < self._fs_level:
            com.failsafe_clear(t, fs.events[-1].source + " cleared")
            if level > FailsafeAction.NONE:
                com.failsafe(t, level, fs.reason())
        elif level > FailsafeAction.NONE:  # the sources swapped at the same level
            com.failsafe_reason_update(t, fs.reason())
        self._fs_level = level

    def _clock(self, t: float) -> float:
        return float(self.nav[NAV_T]) if self.mission_clock_nav else t

    def commander_task(self, t: float) -> None:
        port = self.port
        if port is not None:
            port.service(t)  # the ground's requests, between ticks, before the commander
        self._failsafe_eval(t)
        st = self._status = self.commander.tick(t)
        mode = st.mode
        active = mode == Mode.MISSION or mode == Mode.HOLD
        if st.changed or (active and not self._active):
            self._enter(t, mode, active)

    def _enter(self, t: float, mode: Mode, active: bool) -> None:
        """Re-anchor on a mode change (between ticks, off the per-tick path).

        Guidance has one clock (:meth:`_clock`). Entering ``mission`` flies the
        loaded mission from now, ``hold`` holds from here; from standby the
        chain is reset onto the measured actuator state and guidance captures
        the aircraft's state, else it carries on from the current reference.
        """
        hal = self.hal
        clock = self._clock(t)
        engage = active and not self._active
        if engage:
            self.chain.reset(np.asarray(self.nav[NAV_ACT], float))
        nav = self.nav if engage else None
        if mode == Mode.MISSION:
            self.mission_t0 = clock
            self._mission_done_sent = False
            k = self._start_leg
            self._leg_offset = k
            self._hold_alt = self._hold_spd = None
            # the loaded mission (a ground upload replaces it), from its leg k
            self.chain.guidance.mission = self.mission.from_leg(k)
            self.chain.start_mission(clock, nav)
        elif mode == Mode.HOLD:
            self._enter_hold(clock, nav)
        self._active = active
        if mode == Mode.STANDBY:
            hal.disarm()
        elif not hal.armed:
            hal.arm()

    def _enter_hold(self, clock: float, nav) -> None:
        from flightsw.mission_check import hold_inside_envelope

        alt, spd, rate = self._hold_alt, self._hold_spd, self._climb_rate
        # envelope protection: a hold entered outside the envelope's hold margins
        # (a failsafe or a mode change near its edge) returns inside them. The
        # ground's targets were checked against the envelope when they were set
        # and are flown as they are.
        src = self.nav if nav is None else nav
        h = float(src[NAV_ALT]) if alt is None else alt
        v = float(src[NAV_VT]) if spd is None else spd
        if math.isfinite(h) and math.isfinite(v):
            hp, vp = hold_inside_envelope(h, v, self.gate.cfg.envelope)
            if alt is None and hp != h:
                alt, rate = hp, self._protect_climb_rate
            if spd is None and vp != v:
                spd = vp
        if alt is None and spd is None:
            self.chain.enter_hold(clock, nav)
        else:
            self.chain.enter_hold(clock, nav, altitude_m=alt, airspeed_m_s=spd,
                                  climb_rate_m_s=rate if rate > 0.0
                                  else self._protect_climb_rate)

    # ------------------------------------------------- ground requests
    # Called by the port's service() in the commander task (between ticks).
    @property
    def flying(self) -> bool:
        """Armed and the chain flies (mission or hold)."""
        return self._active and self._status.mode in (Mode.MISSION, Mode.HOLD)

    def attach_link(self, sysid: int = 1):
        """The port a ground link talks to (made once; its requests are served
        in the commander task)."""
        if self.port is None:
            from flightsw.vehicle_params import VehicleParams
            from flightsw.vehicle_port import VehicleLinkPort

            self.params = VehicleParams(self)
            self.port = VehicleLinkPort(self, sysid)
        return self.port

    def lq_maximum(self, key: str) -> float:
        """A Bryson maximum of the weight set flown (changed by the ground, or as
        designed): keys of :meth:`DesignWeights.with_maxima`."""
        if key in self._lq_maxima:
            return self._lq_maxima[key]
        return self._flown_weights().maximum(key)

    def _flown_weights(self):
        """The weight set the schedule was designed with (loaded once)."""
        if self._weights is None:
            from flightsw.control.weights import load_weights

            self._weights = load_weights(self.spec.weights)
        return self._weights

    def set_lq_maximum(self, key: str, value: float) -> str:
        """Re-design the gains with this Bryson maximum (off the control path); ""
        or why not."""
        if self.arch != "lq-alloc":
            return f"the {self.arch} architecture flies fixed thesis gains"
        new = dict(self._lq_maxima, **{key: value})
        try:
            self._flown_weights().with_maxima(new)  # refuses what cannot apply
        except ValueError as e:
            return str(e)
        self._lq_maxima = new
        self.chain.redesign(new, bool(self.hal.lockstep))
        return ""

    def hold_targets(self) -> tuple[float | None, float | None]:
        """The hold's ground-set altitude and airspeed targets (None: of entry)."""
        return self._hold_alt, self._hold_spd

    def request_hold_targets(self, t: float, altitude_m: float | None,
                             airspeed_m_s: float | None, climb_rate_m_s: float) -> None:
        """Hold at these targets: re-entered now in hold, or leaving the mission."""
        self._hold_alt, self._hold_spd = altitude_m, airspeed_m_s
        self._climb_rate = climb_rate_m_s
        mode = self.commander.state.mode
        if mode == Mode.HOLD and not self.commander.pending:
            self._enter_hold(self._clock(t), None)
        else:
            self.commander.set_mode(t, Mode.HOLD)

    def request_mode(self, t: float, mode: int, confirm: bool = False):
        """The commander's set_mode with this vehicle's mission (a CommandResult);
        ``confirm`` is needed for terminate."""
        if mode == Mode.HOLD:
            self._hold_alt = self._hold_spd = None
        return self.commander.set_mode(t, mode, mission_ok=self.mission_loaded, confirm=confirm)

    def _check_leg(self, leg: int) -> str:
        if not self.mission_loaded:
            return "no mission loaded (upload one)"
        n = len(self.mission.legs)
        return "" if 0 <= leg < n else f"leg {leg} does not exist (the mission has {n})"

    def request_mission_start(self, t: float, leg: int) -> tuple[int, str]:
        """Fly the loaded mission from ``leg`` (now, if already in mission)."""
        from flightsw.commander import ResultCode

        why = self._check_leg(leg)
        if why:
            return int(ResultCode.DENIED), f"mission start: {why}"
        self._start_leg = leg
        if self.commander.state.mode == Mode.MISSION and not self.commander.pending:
            self._enter(t, Mode.MISSION, True)
            return int(ResultCode.ACCEPTED), ""
        r = self.commander.set_mode(t, Mode.MISSION, mission_ok=True)
        return int(r.code), "" if r.accepted else f"mission start: {r.reason}"

    def request_mission_leg(self, t: float, leg: int) -> tuple[int, str]:
        """Jump to ``leg`` while flying the mission; else the leg the next start takes."""
        from flightsw.commander import ResultCode

        why = self._check_leg(leg)
        if why:
            return int(ResultCode.DENIED), f"set mission current: {why}"
        if self.commander.state.mode == Mode.MISSION and not self.commander.pending:
            return self.request_mission_start(t, leg)
        self._start_leg = leg
        return int(ResultCode.ACCEPTED), ""

    @property
    def mission_loaded(self) -> bool:
        """A mission is loaded (a ground station's clear unloads it)."""
        return not self._mission_cleared

    def clear_mission(self) -> None:
        """Unload the mission (MISSION_CLEAR_ALL): nothing to start until the next
        upload; a mission that flies flies on (leave it with a mode change)."""
        self._mission_cleared = True
        self._start_leg = 0

    def load_mission(self, mission) -> None:
        """Replace the loaded mission (validated); a mission that flies flies on
        until the next start."""
        self.mission = mission
        self._mission_cleared = False
        self._start_leg = 0

    def guidance_task(self, t: float) -> None:
        if not self._active:
            return
        clock = self._clock(t)
        self.t_mission = clock - self.mission_t0
        self.chain.guide(clock)
        if (self._status.mode == Mode.MISSION and not self._mission_done_sent
                and self.chain.mission_done(clock)):
            # the last leg is over: hold from here
            self._mission_done_sent = True
            self._start_leg = 0  # the next start flies the whole mission
            self.commander.mission_finished(t)

    def controller(self, t: float) -> None:
        # on a nav dropout the chain holds its last commands: nothing integrates
        if self._active and not self.gate.hold_outputs:
            self.chain.compute(self.nav)

    def allocator(self, t: float) -> None:
        if self._active and not self.gate.hold_outputs:
            self.chain.allocate_commands(self.dt)
            self.unmet_count.add(self.chain.ctrl.saturated)

    def controller_update(self, t: float) -> None:
        # the controller's own models (servos, engine lag) and its integrators,
        # from what the allocator commanded this tick
        if self._active and not self.gate.hold_outputs:
            self.chain.advance(self.dt)

    def actuator_output(self, t: float) -> None:
        hal = self.hal
        mode = self._status.mode
        if mode == Mode.TERMINATE:
            hal.write_actuators(self.commander.termination_outputs)
        elif not self._active:
            hal.write_actuators(hal.limits.failsafe)  # disarmed: the HAL emits failsafe
        elif self._hold_trim:
            hal.write_actuators(self.chain.ctrl.u_trim)
        elif self.force_output:
            hal.write_forces(self.chain.output)
        else:
            hal.write_actuators(self.chain.output)
        self._publish(t)

    def _publish(self, t: float) -> None:
        ctrl = self.chain.ctrl
        hal = self.hal
        st = self._status
        mode = st.mode
        w = self._rec_writer
        np.copyto(w.nav, self.nav)
        np.copyto(w.x_ref, self.chain.x_ref)
        np.copyto(w.u_cmd, ctrl.u_cmd)
        np.copyto(w.u_out, hal.outputs)
        np.copyto(w.u_trim, ctrl.u_trim)
        np.copyto(w.unmet, ctrl.unmet)
        exe = self._exe
        # the mission leg guidance flies (-1: not flying the mission); the
        # record's int16 takes the float leg truncated, as numpy's cast does
        leg = (int(self._guide_ff[FF_LEG] + self._leg_offset) if mode == Mode.MISSION
               else -1)
        w.pack(self._tick, t, self.t_mission, hal.nav_age_s(), self.health_word,
               exe.slips if exe is not None else 0,
               exe.overruns if exe is not None else 0,
               exe.event_count if exe is not None else 0,
               leg, self.failsafe.active, mode, st.armed, self.gate.status,
               ctrl.saturated, self._mission_done_sent,  # until the next mission start
               self._fs_level, self.chain_stuck_mask(), st.armed or self.prearm_ok)
        self._tick += 1
        self.ring.publish(self.rec)

    def telemetry(self, t: float) -> None:
        # the newest complete record: what the ground link reports
        self.ring.latest(self.latest)

    def flight_log(self, t: float) -> None:
        if self.log_task is not None:
            self.log_task.run(t)

    def health_report(self, t: float) -> None:
        mon = self.health
        self.health_word = mon.update(t, collect_inputs(self._exe, self.gate, self.hal,
                                                        self.unmet_count))
        # the chain's tasks do not run while it is down: the task_fault source
        # is judged here too (a low-rate task restarting is reported, not acted on),
        # and the commander applies it here (the outputs stay latched at failsafe)
        self._failsafe_eval(t)
        exe = self._exe
        chain_down = exe is not None and not exe.chain_ok
        if chain_down and self.commander.pending:
            self._status = self.commander.tick(t)
        self.prearm_ok = self._prearm_ok_now()
        if chain_down:
            # no actuator_output task publishes while the chain is down: one record
            # a health period keeps the failsafe (and the latched outputs) in the
            # flight log and telemetry; the chain's tasks are not running, so this
            # is the ring's only writer
            self._publish(t)

    def _prearm_ok_now(self) -> bool:
        """The pre-arm checks on the newest published record (a consistent
        snapshot: this may run on the health thread, so the nav is not read
        from the HAL; only its fault flags and error count, plain attributes)."""
        from flightsw.navgate import NavStatus

        if self._status.armed:
            return True
        rec = self._prearm_rec
        if self.ring.latest(rec) == 0:
            return False
        hal = self.hal
        st = int(rec["nav_status"])
        return run_prearm(self.prearm_cfg, nav=rec["nav"],
                          nav_valid=st in (NavStatus.OK, NavStatus.OUT_OF_ENVELOPE),
                          nav_age_s=float(rec["nav_age_s"]), schedule=self.sched,
                          outputs_present=True, outputs_faulted=hal.faulted,
                          fault_reason=hal.failsafe_reason if hal.faulted else "",
                          output_errors=hal.output_errors,
                          mission=self.mission if self.mission_loaded else None).ok

    def bind(self, exe) -> None:
        if abs(exe.period - self.dt) > 1e-12:
            raise ValueError(f"the executive runs at {1 / exe.period:g} Hz; the gain schedule "
                             f"and the chain were built for {1 / self.dt:g} Hz")
        self._exe = exe
        exe.bind("nav_input", self.nav_input, reset=self.on_reset)
        exe.bind("commander", self.commander_task)
        exe.bind("guidance", self.guidance_task)
        exe.bind("controller", self.controller)
        exe.bind("allocator", self.allocator)
        exe.bind("controller_update", self.controller_update)
        exe.bind("actuator_output", self.actuator_output)
        exe.bind("telemetry", self.telemetry)
        exe.bind("flight_log", self.flight_log)
        exe.bind("health_report", self.health_report)


class _RecordWriter:
    """Fills the vehicle's record in place with few calls per tick.

    The array fields through views made once (``np.copyto``); the scalar
    fields with one ``struct.pack_into`` per run of adjacent fields, at the
    offsets of the record's dtype (:data:`flightsw.record.RECORD_DTYPE`,
    little-endian and packed): the bytes are those numpy's field by field
    assignment writes (floats exact, integers in range, bools 0 or 1).
    """

    _HEAD = ("tick", "t", "t_mission")
    _TAIL = ("health", "slips", "overruns", "events", "leg", "failsafe_flags", "mode",
             "armed", "nav_status", "saturated", "mission_done", "failsafe", "stuck",
             "prearm_ok")
    #: struct codes of the tail; '?' for the bool fields (truthiness, 0 or 1)
    _TAIL_CODES = "IIIIhHB?B??BB?"

    def __init__(self, rec: np.ndarray):
        import struct

        dt = rec.dtype
        self.rec = rec
        self.nav = rec["nav"]
        self.x_ref = rec["x_ref"]
        self.u_cmd = rec["u_cmd"]
        self.u_out = rec["u_out"]
        self.u_trim = rec["u_trim"]
        self.unmet = rec["unmet"]
        self._buf = rec.reshape(1).view(np.uint8)

        def run(names: tuple[str, ...], codes: str) -> tuple[struct.Struct, int]:
            off = dt.fields[names[0]][1]
            end = off
            for n, c in zip(names, codes, strict=True):
                f = dt.fields[n]
                if f[1] != end or f[0].itemsize != struct.calcsize("<" + c):
                    raise AssertionError(f"record field {n}: not where the writer packs it")
                end += f[0].itemsize
            return struct.Struct("<" + codes), off

        self._head, self._head_off = run(self._HEAD, "qdd")
        self._age, self._age_off = run(("nav_age_s",), "d")
        self._tail, self._tail_off = run(self._TAIL, self._TAIL_CODES)

    def pack(self, tick, t, t_mission, nav_age, health, slips, overruns, events, leg,
             fs_flags, mode, armed, nav_status, saturated, mission_done, fs_level, stuck,
             prearm_ok) -> None:
        b = self._buf
        self._head.pack_into(b, self._head_off, tick, t, t_mission)
        self._age.pack_into(b, self._age_off, nav_age)
        self._tail.pack_into(b, self._tail_off, health, slips, overruns, events, leg,
                             fs_flags, mode, armed, nav_status, saturated, mission_done,
                             fs_level, stuck, prearm_ok)


def _jsonable(o):
    """Header metadata as plain JSON types (numpy scalars and arrays, paths)."""
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, (str, int, float, bool)) or o is None:
        return o
    return str(o)


def summarise(log: dict, af) -> dict:
    """Flight summary from flight arrays (:func:`flightsw.flightlog.convert.flight_arrays`)."""
    x, ref = log["x"], log["ref"]
    alt_err = -(x[:, 2] - ref[:, 2])
    horiz = np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])
    s = log["surfaces"][:, :3]
    act = af.actuators
    lim = np.array([act.rudder_limit_rad, act.elevon_limit_rad, act.elevon_limit_rad])
    return {
        "duration_s": float(log["t"][-1] - log["t"][0]) if log["t"].size else 0.0,
        "max_alt_error_m": float(np.max(np.abs(alt_err))),
        "mean_abs_alt_error_m": float(np.mean(np.abs(alt_err))),
        "rms_alt_error_m": float(np.sqrt(np.mean(alt_err**2))),
        "max_path_error_m": float(np.max(horiz)),
        "max_thrust_N": float(np.max(log["thrust"])),
        "max_surface_deg": float(np.max(np.abs(s)) * 180 / np.pi),
        "limit_violations": int(np.count_nonzero((np.abs(s) > lim + 1e-9).any(axis=1))),
        "final_alt_m": float(-x[-1, 2]),
    }
