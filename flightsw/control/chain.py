"""The control chain as one object: guidance -> scheduled LQ -> allocator.

Built once from an airframe, a gain schedule and a mission, and used both by
the in-process scenarios (:mod:`flightsw.scenario`) and by the executive's
tasks (:mod:`flightsw.vehicle`), so the two fly exactly the same code. Per
tick: :meth:`guide` (reference at guidance time), :meth:`compute` (LQ demand
from the nav vector), :meth:`allocate_commands` (the tick's outputs: commands
inside the limits, or the forces) and :meth:`advance` (the controller's states
over the tick: servo and engine models, integrators). The controller is the
schedule architecture's (:func:`flightsw.control.factory.make_controller`).
Nothing is allocated per tick.

Engagement and mode changes are bumpless (:mod:`flightsw.guidance`): the first
:meth:`compute` after :meth:`reset` captures the aircraft's state onto the
path (the reference starts where the aircraft is and how it moves, with the
air mass it is carried by, and blends onto the mission); :meth:`start_mission`
and :meth:`enter_hold` between ticks switch the path, captured from the
aircraft's state before the controller has flown (engagement from standby)
and from the current reference once it has, so the controller's error state
carries on through a mode change. Guidance time is one clock for
:meth:`guide`, :meth:`start_mission`, :meth:`enter_hold` and
:meth:`mission_done` (the mission flies from the time :meth:`start_mission`
gives it; 0 until then).

Stuck surfaces (issue 11; :mod:`flightsw.control.stuck`): a surface is stuck
when declared (:meth:`declare_stuck`, by a ground command or the vehicle
config) or detected from the nav vector's measured positions against the
servo model of the commands sent (:class:`~flightsw.control.stuck.StuckDetector`,
in :meth:`compute`, fed in :meth:`advance`). Either way the controller pins it
(:meth:`flightsw.control.lq_alloc.LqAllocController.set_stuck`) and the
allocator flies the remaining controls around it. :attr:`stuck_mask`,
:attr:`stuck_positions`, :attr:`stuck_seq` and the last event's
:attr:`stuck_reason` (a constant string), :attr:`stuck_index` and
:attr:`stuck_t` are for the record, health and STATUSTEXT. Only ``lq-alloc``
re-allocates; the thesis' architectures refuse a declaration (ValueError) and
run no detector.
"""

from __future__ import annotations

import math

import numpy as np

from flightsw.control.factory import make_controller
from flightsw.control.schedule import GainSchedule
from flightsw.control.stuck import (
    N_SURF,
    REASON_CLEARED,
    REASON_DECLARED,
    REASON_DETECTED,
    StuckDetector,
    load_stuck_config,
    surface_index,
)
from src_common.state import (
    NAV_ACT,
    NAV_ALPHA,
    NAV_ALT,
    NAV_BETA,
    NAV_MACH,
    NAV_T,
    NAV_THRUST,
    NAV_VT,
    NAV_X,
)

_NAV_ACT0 = NAV_ACT.start


def trim_feedforward_for(arch: str) -> bool:
    """Per-architecture trim feed-forward from ``config/control/lq.yaml``."""
    from src_common.config import Section, load_yaml, resolve_config

    p = resolve_config("lq", "control")
    sec = Section(load_yaml(p), p).section("trim_feedforward", required=False)
    return sec.bool(arch, True)


class ControlChain:
    """Guidance, controller and allocator of one architecture over one mission."""

    def __init__(self, airframe, sched: GainSchedule, mission, trim_feedforward: bool = True,
                 detect_stuck: bool | None = None, surface_feedback: bool = True):
        """``detect_stuck``: run the stuck-surface detector (None: ``stuck.detect`` of
        ``config/control/allocation.yaml``); only with real surface feedback.
        ``surface_feedback``: the nav vector's actuator positions are measured (False
        on a binding whose nav echoes the commands: a weight set with
        ``actuator_feedback: measured`` then flies its internal servo and engine
        models, never the echo as a measurement)."""
        from flightsw.guidance import Guidance
        from src_common.atmosphere import isa

        self.airframe = airframe
        self.sched = sched
        self.arch = sched.arch
        self.mission = mission
        xt = np.zeros(12)

        def alpha_of(v: float, h: float, gamma: float, bank: float) -> float:
            # trim angle of attack from the schedule (guidance turns it into pitch);
            # the trim state alone, interpolated as the full lookup does it
            _, _, _, a = isa(h)
            sched.lookup_trim_state(h, v / a, xt)
            return math.atan2(xt[5], xt[3])

        self.guidance = Guidance(mission, trim=alpha_of)
        self.ctrl = make_controller(sched, airframe, trim_feedforward)
        # the controller reads the air-mass velocity of guidance's capture in place
        self.ctrl.gust_ref = self.guidance.gust_ref
        # a weight set with actuator_feedback: measured flies the measured surface
        # positions and thrust in the LQ's servo and engine states (docs/margins.md)
        self._measured = (surface_feedback
                          and getattr(self.ctrl, "actuator_feedback", "model") == "measured")
        self.resolver = None
        self.x_ref = self.guidance.x_ref
        self.gamma = 0.0
        self._t = 0.0  # guidance time of the last guide()
        self._engaged = False  # compute() has run since reset(): the controller flies
        # stuck surfaces: what is published, and the detector
        self.stuck_mask = 0  #: bit i set: surface i (actuator order) is stuck
        self.stuck_positions = np.full(5, math.nan)  #: rad where stuck, NaN elsewhere
        self.stuck_seq = 0  #: count of stuck events (declared, detected, cleared)
        self.stuck_reason = ""  #: the last event's reason (a constant string)
        self.stuck_index = -1  #: the last event's surface
        self.stuck_t = math.nan  #: the last event's nav time, s
        self._meas = np.zeros(5)  # the last measured actuator positions
        self._nav_t = 0.0
        self.detector = None
        if self.ctrl.supports_stuck:
            scfg = load_stuck_config()
            if scfg.detect if detect_stuck is None else detect_stuck:
                mode = sched.meta.get("actuators", airframe.actuators.mode)
                # re-discretised if the ticks are another length
                dt = sched.meta.get("dt") or 0.01
                self.detector = StuckDetector(scfg, airframe.actuators, dt,
                                              instant=(mode == "instant"))

    @property
    def output(self) -> np.ndarray:
        """Last output: six forces/moments (thesis-force) or five actuator commands."""
        return self.ctrl.output

    def reset(self, u_now: np.ndarray) -> None:
        """Start from the actuator state ``u_now`` (5); the next compute() engages.

        Stuck surfaces stay stuck (and pinned where they are).
        """
        self.ctrl.reset(u_now)
        for i in range(N_SURF):
            if self.stuck_mask & (1 << i):
                self.ctrl.set_stuck(i, self.stuck_positions[i])
        if self.detector is not None:
            self.detector.reset(u_now, self._nav_t)
        self._engaged = False

    # ------------------------------------------------------------ stuck surfaces
    def declare_stuck(self, surface: int | str, position_rad: float | None = None,
                      t: float | None = None) -> None:
        """Surface (index 0..3 or name) stuck at ``position_rad``, or where it was last
        measured (None); the allocator flies around it from the next tick.

        ``t``: the event's time for :attr:`stuck_t` (default the last nav time).
        Between ticks. Raises ValueError (one line) for an unknown surface, a
        non-finite position, or an architecture that cannot re-allocate.
        """
        i = surface_index(surface)
        if not self.ctrl.supports_stuck:
            self.ctrl.set_stuck(i, position_rad)  # raises, naming the architecture
        p = self._meas[i] if position_rad is None else float(position_rad)
        if not math.isfinite(p):
            raise ValueError(f"stuck position of surface {surface!r} must be finite, "
                             f"got {position_rad!r}")
        self._stuck(i, p, REASON_DECLARED, self._nav_t if t is None else t)
        if self.detector is not None:
            self.detector.stuck[i] = True  # nothing more to detect on it

    def clear_stuck(self, surface: int | str, t: float | None = None) -> None:
        """The surface moves again (a ground command): freed in the allocator, the
        detector re-armed for it. Clearing a surface that is not stuck does nothing."""
        i = surface_index(surface)
        if not self.stuck_mask & (1 << i):
            return
        self.ctrl.set_stuck(i, None)
        if self.detector is not None:
            self.detector.clear(i)
            self.detector.expected[i] = self._meas[i]
            self.detector.rate[i] = 0.0
        self.stuck_mask &= ~(1 << i)
        self.stuck_positions[i] = math.nan
        self._event(i, REASON_CLEARED, self._nav_t if t is None else t)

    def _stuck(self, i: int, p: float, reason: str, t: float) -> None:
        self.ctrl.set_stuck(i, p)
        self.stuck_mask |= 1 << i
        self.stuck_positions[i] = p
        self._event(i, reason, t)

    def _event(self, i: int, reason: str, t: float) -> None:
        self.stuck_index = i
        self.stuck_reason = reason
        self.stuck_t = t
        self.stuck_seq += 1

    def start_mission(self, t: float, nav: np.ndarray) -> None:
        """Fly the loaded mission from guidance time ``t``, anchored where the aircraft is.

        Between ticks. Before the controller has flown (after :meth:`reset`)
        the reference is captured from ``nav``; once it flies, from the
        current reference (:meth:`flightsw.guidance.Guidance.start_mission`).
        """
        self.guidance.start_mission(t, None if self._engaged else nav)
        self._engaged = True
        self.guide(t)

    def enter_hold(self, t: float, nav: np.ndarray, **targets) -> None:
        """Hold altitude, airspeed and track of entry from guidance time ``t``.

        Between ticks; captured as in :meth:`start_mission`
        (:meth:`flightsw.guidance.Guidance.enter_hold`, which also takes the
        ground's ``targets``: ``altitude_m``, ``airspeed_m_s``, ``climb_rate_m_s``).
        """
        self.guidance.enter_hold(t, None if self._engaged else nav, **targets)
        self._engaged = True
        self.guide(t)

    def mission_done(self, t: float) -> bool:
        """The mission's last leg is over at guidance time ``t`` (False while holding)."""
        return self.guidance.mission_done(t)

    def enable_resolver(self, lockstep: bool = True):
        """Turn on the online re-design (thresholds from ``config/control/lq.yaml``)."""
        from flightsw.control.resolve import OnlineResolver
        from src_common.config import Section, load_yaml, resolve_config

        p = resolve_config("lq", "control")
        sec = Section(load_yaml(p), p).section("online_resolve", required=False)
        m = self.sched.meta
        self.resolver = OnlineResolver(
            self.airframe.source, self.arch, m["weights"], m["dt"], m.get("actuators",
                                                                         "realistic"),
            d_alt_m=sec.float("d_alt_m", 250.0, positive=True),
            d_mach=sec.float("d_mach", 0.02, positive=True),
            latency_s=sec.float("latency_s", 0.4, min=0.0), lockstep=lockstep)
        return self.resolver

    def redesign(self, maxima: dict[str, float], lockstep: bool) -> None:
        """Fly gains designed with these Bryson maxima (the ground's LQ parameters):
        the online re-design (started here if it is not on) designs at the
        current condition from the next tick, off the control path, and again
        as the condition moves."""
        r = self.resolver if self.resolver is not None else self.enable_resolver(lockstep)
        r.request(maxima)

    def close(self) -> None:
        if self.resolver is not None:
            self.resolver.close()

    def guide(self, t: float) -> None:
        from flightsw.guidance import FF_GAMMA

        self._t = t
        _, ff = self.guidance.reference(t)
        self.gamma = ff[FF_GAMMA]

    def compute(self, nav: np.ndarray) -> None:
        if not self._engaged:
            # first tick after reset: the reference starts at the aircraft
            self._engaged = True
            if self.guidance.engage(self._t, nav):
                self.guide(self._t)
        a0 = _NAV_ACT0
        m = self._meas
        for i in range(5):
            m[i] = nav[a0 + i]
        self._nav_t = t = nav[NAV_T]
        det = self.detector
        if det is not None:
            found = det.update(t, m)
            if found:
                for i in range(N_SURF):
                    if found & (1 << i) and not self.stuck_mask & (1 << i):
                        self._stuck(i, det.position[i], REASON_DETECTED, t)
        r = self.resolver
        if r is not None:
            if not r.started:
                r.start(nav[NAV_ALT], nav[NAV_MACH])
            d = r.update(nav[NAV_T], nav[NAV_ALT], nav[NAV_MACH])
            if d is not None:
                self.ctrl.set_design(d)
        if self._measured:
            self.ctrl.measure(m, nav[NAV_THRUST])
        self.ctrl.compute(nav[NAV_X], nav[NAV_ALT], nav[NAV_MACH], self.x_ref, self.gamma,
                          nav[NAV_ALPHA], nav[NAV_BETA], nav[NAV_VT])

    def allocate_commands(self, dt: float) -> np.ndarray:
        """The allocation proper: the tick's outputs from :meth:`compute`'s demand
        (:attr:`output`: actuator commands inside the limits, or the forces)."""
        return self.ctrl.allocate(dt)

    def advance(self, dt: float) -> None:
        """The controller's states over the tick, after :meth:`allocate_commands`:
        the servo model and the engine-lag estimate from what was commanded, and
        the integrators (held while their channel's demand is unmet); the stuck
        detector's servo model from the same commands."""
        self.ctrl.advance(dt)
        if self.detector is not None:
            self.detector.predict(self.ctrl.u_cmd, dt)
