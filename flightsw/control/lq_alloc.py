"""``lq-alloc``: ours, the LQ designed on the actuators and a limit-aware allocator.

The LQ is designed on the actuators (``du = -K e``) through the
control-effectiveness matrix, with the engine lag as a design state and
integral action on altitude and cross-track; the limit-aware allocator turns
``u_trim + du`` into commands inside position and rate limits, and each
integrator stops while its channel's demand is unmet (anti-windup).

The LQ's inputs are the schedule's (:data:`flightsw.control.schedule.B_ACT_INPUTS`:
rudder, elevon_left, elevon_right, throttle); the allocator's are those of
``config/control/allocation.yaml`` (in the contract order), and the
controller maps between the two, and to the five actuator commands, by name.

Flap as a secondary pitch effector
    With a five-input allocator (rudder, elevons, flap, throttle: the
    ``flap-secondary`` variant of ``config/control/allocation.yaml``) the
    split flap is a secondary pitch effector about its scheduled trim: the
    allocator moves it only when the elevons' box binds. The LQ still sees
    four inputs: its elevon commands are *virtual*, the real elevon plus the
    symmetric elevon that gives the pitch moment the flap adds over its trim.
    The flap's moment curve is far from linear (its slope at 30 deg is about
    60 % of that at the 5 deg trim), so both the allocator and this conversion
    use the scheduled load curve ``D_flap`` (:mod:`flightsw.control.flap_curve`):
    each tick the flap's column is the curve's slope at the last flap command,
    the demand is corrected by the tangent's offset from the curve there (so
    the linear model is exact at the last command on every axis; the flap's
    operating point and preferred position stay its trim), and the virtual
    elevon carries the curve's moment at the new command,
    ``(D_M(f) - D_M(f_trim)) / (B_eL[M] + B_eR[M])``. The virtual commands are
    what the command-rate and servo states of the design carry (the flap has
    the elevons' servo), so the design's state stays consistent with the pitch
    moment actually commanded.

Stuck surfaces
    :meth:`LqAllocController.set_stuck` pins a surface where it is stuck: its
    allocator box is ``lo = hi = position`` (:meth:`ConstrainedAllocator.pin`),
    so the allocator re-allocates the LQ's demand over the remaining inputs
    (the other elevon, the rudder, the flap with the five-input allocation,
    the throttle) and counts the stuck surface's effect as a known input in
    what it achieves; the LQ's command state for that input is what was
    commanded, i.e. the stuck position, and its servo-model state is set
    there at rest, so the design's state matches the surface and nothing
    winds up. A flap outside the allocator (four-input allocation) is
    commanded at its stuck position instead of its trim.

Actuator feedback (``actuator_feedback`` of the weight set)
    ``model`` (the default): the design's servo and engine states come from
    the controller's internal models driven by its own commands. A loop
    broken at the actuator inputs then sees them as a feed-forward: the
    stability margins are those of docs/margins.md. ``measured``: they come
    from the measured surface positions (the nav vector's ``NAV_ACT``; the
    rates their backward difference over the tick) and the measured thrust
    (over the full-throttle thrust), handed over each tick by
    :meth:`LqAllocController.measure` before :meth:`compute`; with the flap
    as secondary pitch effector the measured elevons carry the measured
    flap's moment as virtual elevon, as the commands do. A tick without a
    fresh measurement uses the internal models (which always run). The gain
    is the same.

Gust feed-forward filter (``gust_filter_s`` of the weight set)
    With a disturbance model the measured gust (inertial minus air-data
    velocity) is fed forward through its gain columns. A first-order low-pass
    of time constant ``gust_filter_s`` on the gust states (per tick, at the
    control period) keeps the turbulence's high-frequency content from driving
    the elevons into their rate limit: it lies outside the stabilising loop
    (the gust is zero in the linearisation), so the stability margins do not
    change. 0 (the default): unfiltered.

Anti-windup
    Per channel: the altitude integrator holds while the allocator leaves
    longitudinal demand (X, Z or M) unmet, the cross-track integrator while
    lateral demand (Y, L or N) is unmet; "unmet" is more than
    ``unmet_threshold`` of the axis' typical magnitude (the allocator's axis
    weight, ``config/control/allocation.yaml``). A saturated rudder does not
    stop the altitude integrator, and a flap that carries the pitch moment but
    not all the lift does.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightsw.control.allocation import (
    AllocationConfig,
    ConstrainedAllocator,
    load_allocation_config,
)
from flightsw.control.base import ACT, G0, ControllerBase
from flightsw.control.compensator import CompensatorSpec, SymmetricCompensator
from flightsw.control.flap_curve import curve_at
from flightsw.control.schedule import AXES, B_ACT_INPUTS, GainSchedule
from src_common.config import ConfigError

#: the surfaces with a servo model in the design (states d_rud, d_el, d_er), in its order
SERVO_INPUTS = ("rudder", "elevon_left", "elevon_right")


def allocation_config_for(schedule: GainSchedule) -> AllocationConfig:
    """The allocation the schedule's weight set names (``allocation_variant``), checked.

    Its inputs must be the LQ's (:data:`B_ACT_INPUTS`), or those and the flap
    (the flap as secondary pitch effector); anything else is a
    :class:`~src_common.config.ConfigError` naming the file and key.
    """
    from flightsw.control.weights import load_weights

    name = schedule.meta.get("weights")
    variant = None if name is None else load_weights(name).allocation_variant
    cfg = load_allocation_config(variant=variant)
    lq = set(B_ACT_INPUTS)
    if set(cfg.inputs) not in (lq, lq | {"flap"}) or len(cfg.inputs) != len(set(cfg.inputs)):
        key = "inputs" if variant is None else f"variants.{variant}.inputs"
        raise ConfigError(cfg.source, key,
                          f"the controller allocates {list(B_ACT_INPUTS)} or, with the flap "
                          f"as secondary pitch effector, those and 'flap'; "
                          f"got {list(cfg.inputs)}")
    return cfg


class LqAllocController(ControllerBase):
    """Scheduled LQ on the actuators, limit-aware allocation, per-channel anti-windup.

    Parameters
    ----------
    schedule
        Gain schedule of ``lq-alloc`` (inputs :data:`B_ACT_INPUTS`).
    allocator
        A :class:`~flightsw.control.allocation.ConstrainedAllocator` in the
        actuator space over the LQ's inputs, or those and the flap (then the
        flap is a secondary pitch effector and the schedule must hold its load
        curve ``D_flap``); :meth:`for_airframe` builds it.
    mass_kg, engine_tau_s, thrust_max_fn
        For the throttle feed-forward of climbs and descents and the engine-lag
        state estimate. ``thrust_max_fn(alt)`` is the full-throttle thrust, N.
    actuator_model
        ``(natural frequency rad/s, damping)`` of the surfaces' servos, for
        a design with servo states (``d_rud`` ...); None without.
    actuator_feedback
        ``"model"`` or ``"measured"`` (see the module docstring).
    gust_filter_s
        Time constant (s) of the low-pass on the gust states; 0: none.
    pitch_compensator
        A series lead-lag on the symmetric elevon command
        (:mod:`flightsw.control.compensator`); None: none.
    """

    def __init__(self, schedule: GainSchedule, allocator: ConstrainedAllocator,
                 mass_kg: float, engine_tau_s: float, thrust_max_fn: Callable[[float], float],
                 actuator_model: tuple[float, float] | None = None,
                 stuck_allocator: ConstrainedAllocator | None = None,
                 actuator_feedback: str = "model", gust_filter_s: float = 0.0,
                 release_flap_rad: float | None = None,
                 pitch_compensator: CompensatorSpec | None = None):
        super().__init__(schedule)
        if not (math.isfinite(gust_filter_s) and gust_filter_s >= 0.0):
            raise ValueError(f"gust_filter_s must be finite and >= 0, got {gust_filter_s!r}")
        if actuator_feedback not in ("model", "measured"):
            raise ValueError(f"actuator_feedback must be 'model' or 'measured', got "
                             f"{actuator_feedback!r}")
        lq = schedule.inputs
        if tuple(lq) != B_ACT_INPUTS:
            raise ValueError(f"the schedule's inputs must be {B_ACT_INPUTS} (the columns of "
                             f"B_act); got {lq}")
        self.mass = mass_kg
        self.tau_e = engine_tau_s
        self.thrust_max = thrust_max_fn
        self._act_lq = np.array([ACT[n] for n in lq], dtype=np.int64)
        self._servo_lq = np.array([lq.index(n) for n in SERVO_INPUTS], dtype=np.int64)
        self._servo_act = np.array([ACT[n] for n in SERVO_INPUTS], dtype=np.int64)
        self._i_thr = lq.index("throttle")
        self._i_el = lq.index("elevon_left")
        self._i_er = lq.index("elevon_right")
        self._thr = ACT["throttle"]
        self._flap = ACT["flap"]
        self._m = AXES.index("M")
        n_lq = len(lq)
        self.du = np.zeros(n_lq)  # the LQ's command about trim, its input order
        self._u_lq = np.zeros(n_lq)  # the LQ's inputs as commanded (virtual elevons)
        # the allocator flown, and the one flown while a surface is stuck (with the
        # flap as secondary pitch effector when the first has no flap; else the same)
        self._bindings = [self._binding(allocator, schedule)]
        self._bindings.append(self._bindings[0] if stuck_allocator is None
                              else self._binding(stuck_allocator, schedule))
        self._bind(0)
        self._tau = np.zeros(6)
        self._v_cmd = np.zeros(len(SERVO_INPUTS))  # servo model's input (virtual surfaces)
        self.thr_est = 0.0  # engine-lag estimate: the throttle the engine has reached
        self._thr_ff = 0.0
        # flap as a secondary pitch effector (five-input allocator)
        self.b_flap = np.zeros(6)  # the flap's column this tick (curve slope at its last command)
        nf = schedule.flap_grid.size
        self._fgrid = schedule.flap_grid
        self._fcurve = np.zeros((nf, 6)) if nf else np.zeros((0, 6))
        self._d_prev = np.zeros(6)
        self._d_trim = np.zeros(6)
        self._d_cmd = np.zeros(6)
        # internal model of the second-order servos (position, rate) for the
        # actuator states of the design; exact discretisation per tick
        self.act_model = actuator_model
        self.act = np.zeros((len(SERVO_INPUTS), 2))
        self._act_phi = None
        self._act_dt = None
        # command-rate design: K gives the command rate from [x; last command]
        self.has_cmd = "cmd_rudder" in schedule.states
        self._cmd_e = np.zeros(n_lq)
        # stuck surfaces (actuator order, the four surfaces)
        self.stuck = np.zeros(4, dtype=np.bool_)
        self.stuck_position = np.zeros(4)
        self._servo_of_act = np.full(5, -1, dtype=np.int64)
        for j, a in enumerate(self._servo_act):
            self._servo_of_act[a] = j
        self._lq_of_act = np.full(5, -1, dtype=np.int64)
        for j, a in enumerate(self._act_lq):
            self._lq_of_act[a] = j
        self._flap_stuck = False  # the flap stuck and not allocated: command it there
        self._n_stuck = 0
        # freeing the last stuck surface: the stuck-surface allocation flies on until
        # its flap command is within release_flap_rad of trim (no flap step)
        if release_flap_rad is None:
            from flightsw.control.stuck import load_stuck_config

            release_flap_rad = load_stuck_config().release_flap_rad
        if not (math.isfinite(release_flap_rad) and release_flap_rad > 0.0):
            raise ValueError(f"release_flap_rad must be finite and > 0, got {release_flap_rad!r}")
        self.release_flap_rad = float(release_flap_rad)
        self._releasing = False
        # measured actuator feedback (measure()): positions of the servo surfaces
        # (virtual elevons) this tick and last, the flap, the thrust
        self.actuator_feedback = actuator_feedback
        self._meas = np.zeros(len(SERVO_INPUTS))
        self._meas_prev = np.zeros(len(SERVO_INPUTS))
        self._meas_flap = 0.0
        self._meas_thrust = 0.0
        self._meas_fresh = False
        self._meas_dt = float(schedule.meta.get("dt") or 0.01)
        self.measured_ticks = 0  # ticks flown on measured actuator states
        # first-order low-pass on the gust states before their feed-forward
        # (per tick at the control period; 0: unfiltered)
        self.gust_filter_s = float(gust_filter_s)
        self._gust_a = (math.exp(-self._meas_dt / gust_filter_s) if gust_filter_s > 0
                        else 0.0)
        self._gust_f = np.zeros(3)
        self._gust_f_init = False
        # the symmetric elevon command through the series compensator; what it added
        # this tick (the command state of a command-rate design is the LQ's own)
        self.compensator = (None if pitch_compensator is None
                            else SymmetricCompensator(pitch_compensator, self._meas_dt))
        self._comp_add = 0.0
        self._comp_settle = True

    @staticmethod
    def _binding(allocator: ConstrainedAllocator, schedule: GainSchedule) -> dict:
        """The allocator and its index maps and buffers (checked)."""
        lq = schedule.inputs
        cfg = allocator.config
        names = cfg.inputs
        if tuple(cfg.axes) != AXES:
            raise ValueError(f"the allocator's axes must be {AXES} (the rows of B_act); "
                             f"got {cfg.axes}")
        flap = "flap" in names
        if set(names) != set(lq) | ({"flap"} if flap else set()):
            raise ValueError(f"the allocator's inputs must be {lq}, or those and 'flap'; "
                             f"got {names}")
        if flap and schedule.D_flap.size == 0:
            raise ValueError("the schedule has no flap load curve (D_flap): rebuild it")
        n_a = len(names)
        act_a = np.array([ACT[n] for n in names], dtype=np.int64)
        a_of_act = np.full(5, -1, dtype=np.int64)  # allocator input of each actuator
        for i, a in enumerate(act_a):
            a_of_act[a] = i
        return {
            "allocator": allocator, "flap_alloc": flap,
            # index maps, by name: LQ input j is allocator input _a_lq[j] and actuator
            # _act_lq[j]; allocator input i is actuator _act_a[i]
            "_a_lq": np.array([names.index(n) for n in lq], dtype=np.int64),
            "_act_a": act_a, "_a_of_act": a_of_act,
            "_a_flap": names.index("flap") if flap else -1,
            "_lon": np.array([cfg.axes.index(a) for a in ("X", "Z", "M")], dtype=np.int64),
            "_lat": np.array([cfg.axes.index(a) for a in ("Y", "L", "N")], dtype=np.int64),
            "_axis_w": cfg.axis_weight * (1.0 / cfg.unmet_threshold),
            "_u_alloc": np.zeros(n_a),  # the allocator's last real command, its order
            "_B_alloc": np.zeros((6, n_a)),  # effectiveness, allocator order
            "_u0_alloc": np.zeros(n_a),  # operating point (trim), allocator order
            "_du_alloc": np.zeros(n_a),
            "_pref": np.zeros(n_a),
        }

    def _bind(self, k: int) -> None:
        """Fly binding ``k`` (0: the configured allocator, 1: the stuck-surface one)."""
        for key, v in self._bindings[k].items():
            setattr(self, key, v)
        self._binding_k = k

    supports_stuck = True

    def set_stuck(self, i: int, position: float | None) -> None:
        """Surface ``i`` (actuator index 0..3) stuck at ``position`` rad, or freed (None).

        Between ticks. The allocator pins it (box ``lo = hi``) and re-allocates
        around it; the LQ's command and servo-model states for it are set at
        the position, at rest. With a four-input allocation the stuck-surface
        allocator (the flap as secondary pitch effector, ``stuck.allocation_variant``)
        is flown while any surface is stuck, and after the last one is freed until
        its flap command is back within ``stuck.release_flap_deg`` of trim (the
        flap returns at its rate as the freed surfaces take pitch back; a step
        to trim lost the aircraft).
        """
        if not 0 <= int(i) < 4:
            raise ValueError(f"surface index {i} outside 0..3 (rudder, elevon_left, "
                             f"elevon_right, flap)")
        i = int(i)
        if position is None:
            self.stuck[i] = False
        else:
            if not math.isfinite(position):
                raise ValueError(f"stuck position must be finite, got {position!r}")
            self.stuck[i] = True
            self.stuck_position[i] = float(position)
        self._n_stuck = int(np.count_nonzero(self.stuck))
        k = 1 if self._n_stuck else 0
        self._releasing = False
        if k == 0 and self._binding_k == 1 and self._flap_away():
            # the last surface freed while the stuck-surface allocation has the
            # flap away from its trim: fly it on until the flap is back (allocate())
            self._releasing = True
        elif k != self._binding_k:
            self._switch_binding(k)
        # pins of the allocator flown
        al = self.allocator
        for j in range(4):
            a = self._a_of_act[j]
            if a >= 0:
                al.pin(a, self.stuck_position[j] if self.stuck[j] else None)
                if self.stuck[j]:
                    self._u_alloc[a] = self.stuck_position[j]
        self._flap_stuck = bool(self.stuck[self._flap]) and self._a_of_act[self._flap] < 0
        if position is None:
            return
        p = float(position)
        self.u_cmd[i] = p
        j = self._lq_of_act[i]
        if j >= 0:
            self._u_lq[j] = p
        j = self._servo_of_act[i]
        if j >= 0:
            self._v_cmd[j] = p
            self.act[j, 0] = p
            self.act[j, 1] = 0.0

    def _switch_binding(self, k: int) -> None:
        old = self.allocator
        for j in range(4):
            a = self._a_of_act[j]
            if a >= 0:
                old.pin(a, None)
        self._bind(k)
        np.take(self.u_cmd, self._act_a, out=self._u_alloc)

    def _flap_away(self) -> bool:
        """The flown allocation moves the flap and the configured one does not, and
        the flap's command is further from its trim than ``release_flap_rad``."""
        b0 = self._bindings[0]
        if not self.flap_alloc or b0["flap_alloc"]:
            return False
        f = self._flap
        return abs(self.u_cmd[f] - self.u_trim[f]) > self.release_flap_rad

    @classmethod
    def for_airframe(cls, schedule: GainSchedule, airframe) -> LqAllocController:
        """With the schedule's allocation (:func:`allocation_config_for`) and the airframe's
        mass, engine and servos."""
        from flightsw.control.stuck import load_stuck_config
        from src_common.atmosphere import isa
        from src_common.engine import engine_params, max_thrust

        acfg = allocation_config_for(schedule)
        stuck_cfg = load_stuck_config()

        def make(cfg: AllocationConfig) -> ConstrainedAllocator:
            # set every tick from the schedule; the flap's from its load curve
            b0 = np.zeros((6, cfg.n_inputs))
            for j, name in enumerate(B_ACT_INPUTS):
                b0[:, cfg.inputs.index(name)] = schedule.B_act[0, 0][:, j]
            return ConstrainedAllocator(b0, cfg, demand_space="actuator")

        alloc = make(acfg)
        # flown while a surface is stuck: with the flap, if the configured one has none
        stuck_alloc = None
        variant = stuck_cfg.allocation_variant
        if "flap" not in acfg.inputs and variant:
            scfg = load_allocation_config(variant=variant)
            if "flap" not in scfg.inputs:
                raise ConfigError(scfg.source, f"variants.{variant}.inputs", "the allocation "
                                  "flown while a surface is stuck (stuck.allocation_variant) "
                                  "must have the flap")
            stuck_alloc = make(scfg)
        eng = airframe.engine
        ep = engine_params(eng)

        def tmax(h: float) -> float:
            _, _, rho, _ = isa(h)
            return max_thrust(rho, ep)

        act = airframe.actuators
        servo = ((act.natural_frequency_rad_s, act.damping) if "d_rud" in schedule.states
                 else None)
        from flightsw.control.weights import load_weights

        name = schedule.meta.get("weights")
        w = None if name is None else load_weights(name)
        return cls(schedule, alloc, airframe.mass_kg, eng.time_constant_s, tmax, servo,
                   stuck_allocator=stuck_alloc, release_flap_rad=stuck_cfg.release_flap_rad,
                   actuator_feedback="model" if w is None else w.actuator_feedback,
                   gust_filter_s=0.0 if w is None else w.gust_filter_s,
                   pitch_compensator=None if w is None else w.pitch_compensator)

    def measure(self, act5: np.ndarray, thrust: float) -> None:
        """This tick's measured actuator positions (5, contract order) and thrust (N).

        Before :meth:`compute`; read only with ``actuator_feedback == "measured"``.
        """
        ok = True
        for j in range(len(SERVO_INPUTS)):
            v = act5[self._servo_act[j]]
            ok = ok and math.isfinite(v)
            self._meas[j] = v
        self._meas_flap = float(act5[self._flap])
        # a binding without thrust feedback gives NaN: the engine state then comes
        # from the model (_measured_states); a non-finite surface: the whole tick
        # flies the model's states, never a NaN into the gain
        self._meas_thrust = float(thrust)
        self._meas_fresh = ok and math.isfinite(self._meas_flap)

    def reset(self, u_now: np.ndarray) -> None:
        super().reset(u_now)
        np.take(u_now, self._act_lq, out=self._u_lq)
        np.take(u_now, self._act_a, out=self._u_alloc)
        np.take(u_now, self._servo_act, out=self._v_cmd)
        self.thr_est = float(u_now[self._thr])
        self.act[:, 0] = self._v_cmd
        self.act[:, 1] = 0.0
        self._meas_prev[:] = self._v_cmd
        self._meas_fresh = False
        self._gust_f_init = False
        self._comp_add = 0.0
        self._comp_settle = True

    # ------------------------------------------------------------ compute
    def _gust_states(self, x: np.ndarray, alpha: float, beta: float, vt: float | None,
                     k: int) -> None:
        super()._gust_states(x, alpha, beta, vt, k)
        if self._gust_a == 0.0:
            return
        e, f = self.e, self._gust_f
        if not self._gust_f_init:
            f[:] = e[k:k + 3]
            self._gust_f_init = True
        else:
            a = self._gust_a
            for i in range(3):
                f[i] = a * f[i] + (1.0 - a) * e[k + i]
        e[k:k + 3] = f

    def _lookup(self, alt: float, mach: float) -> None:
        super()._lookup(alt, mach)
        if self.flap_alloc:
            self.s.lookup_flap_curve(alt, mach, self._fcurve)

    def _model_states(self, alt: float, gamma_ref: float) -> int:
        # throttle feed-forward for the flight-path angle: thrust changes by m g sin(gamma)
        tmax = self.thrust_max(alt)
        self._thr_ff = self.mass * G0 * math.sin(gamma_ref) / tmax if tmax > 0 else 0.0
        e, ut = self.e, self.u_trim
        if self.actuator_feedback == "measured" and self._meas_fresh:
            return self._measured_states(alt, tmax)
        e[12] = self.thr_est - (ut[self._thr] + self._thr_ff)
        k = 13
        if self.act_model is not None:
            for j in range(len(SERVO_INPUTS)):
                e[k] = self.act[j, 0] - ut[self._servo_act[j]]
                e[k + 1] = self.act[j, 1]
                k += 2
        return k

    def _measured_states(self, alt: float, tmax: float) -> int:
        """The servo and engine states from this tick's measurement (:meth:`measure`)."""
        self._meas_fresh = False
        self.measured_ticks += 1
        e, ut = self.e, self.u_trim
        if math.isfinite(self._meas_thrust):
            thr = self._meas_thrust / tmax if tmax > 0 else 0.0
        else:
            thr = self.thr_est
        e[12] = thr - (ut[self._thr] + self._thr_ff)
        k = 13
        if self.act_model is None:
            return k
        m = self._meas
        fe = 0.0
        if self.flap_alloc:
            # the measured flap's moment over its trim, as symmetric (virtual) elevon
            curve_at(self._fcurve, self._fgrid, ut[self._flap], self._d_trim, None)
            curve_at(self._fcurve, self._fgrid, self._meas_flap, self._d_cmd, None)
            mm = self._m
            m_el = self.B_act[mm, self._i_el] + self.B_act[mm, self._i_er]
            fe = (self._d_cmd[mm] - self._d_trim[mm]) / m_el if m_el != 0.0 else 0.0
        inv_dt = 1.0 / self._meas_dt
        for j in range(len(SERVO_INPUTS)):
            p = m[j]
            if self._servo_lq[j] in (self._i_el, self._i_er):
                p += fe
            e[k] = p - ut[self._servo_act[j]]
            e[k + 1] = (p - self._meas_prev[j]) * inv_dt
            self._meas_prev[j] = p
            k += 2
        return k

    def _command_states(self, k: int) -> None:
        if not self.has_cmd:
            return
        # the command actually sent last tick (after the allocator's limits),
        # about the trim and the throttle feed-forward
        c, ut = self._cmd_e, self.u_trim
        for j in range(c.shape[0]):
            t = ut[self._act_lq[j]]
            if j == self._i_thr:
                t = t + self._thr_ff
            c[j] = self._u_lq[j] - t
        # the LQ's command before the compensator (as sent where nothing binds)
        c[self._i_el] -= self._comp_add
        c[self._i_er] -= self._comp_add
        self.e[k:k + c.shape[0]] = c

    # ----------------------------------------------------------- allocate
    def allocate(self, dt: float) -> np.ndarray:
        """The LQ's command ``u_trim + du`` inside the limits; returns ``u_cmd``."""
        if self.has_cmd:
            # out is the command rate: integrate it onto the last command
            self.du[:] = self._cmd_e
            self.du += dt * self.out
        else:
            self.du[:] = self.out
        if self.compensator is not None:
            du, i, j = self.du, self._i_el, self._i_er
            if self._comp_settle:
                # the first tick after reset: the compensator holds the symmetric
                # command the aircraft was engaged with (about this trim), no step
                ut = self.u_trim
                self.compensator.reset(0.5 * (self._u_lq[i] - ut[self._act_lq[i]]
                                              + self._u_lq[j] - ut[self._act_lq[j]]))
                self._comp_settle = False
            sym = 0.5 * (du[i] + du[j])
            add = self.compensator.step(sym) - sym
            du[i] += add
            du[j] += add
            self._comp_add = add
        self.du[self._i_thr] += self._thr_ff
        B = self._B_alloc
        for j in range(self._a_lq.shape[0]):
            B[:, self._a_lq[j]] = self.B_act[:, j]
        np.take(self.u_trim, self._act_a, out=self._u0_alloc)
        if self.flap_alloc:
            a = self._allocate_flap(dt)
        else:
            al = self.allocator
            al.set_effectiveness(B)
            al.set_operating_point(self._u0_alloc)
            np.put(self._du_alloc, self._a_lq, self.du)
            a = al.allocate(self._du_alloc, self._u_alloc, dt)
            # the flap stays at its trim (or where it is stuck)
            self.u_cmd[self._flap] = (self.stuck_position[self._flap] if self._flap_stuck
                                      else self.u_trim[self._flap])
            np.take(a.u, self._a_lq, out=self._u_lq)
        u = a.u
        self._u_alloc[:] = u
        np.put(self.u_cmd, self._act_a, u)
        np.take(self._u_lq, self._servo_lq, out=self._v_cmd)
        self.unmet[:] = a.unmet
        self._unmet_flags(a.unmet)
        if self._releasing and not self._flap_away():
            # the flap is back at its trim: the configured allocation takes over
            self._releasing = False
            self._switch_binding(0)
        if self._n_stuck and not a.saturated.any():
            # with a surface pinned the remaining inputs cannot reproduce every
            # axis of the LQ's demand (lift, with the flap standing in for an
            # elevon): that trade is the re-allocation, not a limit, and the
            # aircraft still reaches its altitude and track through attitude.
            # The integrators hold only while a free input's bound binds.
            self.hold_lon = self.hold_lat = self.saturated = False
        return self.u_cmd

    def _allocate_flap(self, dt: float):
        """Five-input allocation: the flap picks up the pitch moment the elevons cannot."""
        B, ut, bf = self._B_alloc, self.u_trim, self.b_flap
        f_trim, f_prev = ut[self._flap], self._u_alloc[self._a_flap]
        curve_at(self._fcurve, self._fgrid, f_trim, self._d_trim, None)
        curve_at(self._fcurve, self._fgrid, f_prev, self._d_prev, bf)
        B[:, self._a_flap] = bf
        al = self.allocator
        al.set_effectiveness(B)
        al.set_operating_point(self._u0_alloc)
        # the LQ's demand is the effect of its four (virtual) inputs; it asks
        # nothing of the flap, which prefers its trim. The flap's real effect
        # near its last command is D(f_prev) - D(f_trim) + B_f (f - f_prev)
        # = B_f (f - f_trim) + r: the allocator is given tau - r, so its model
        # is exact at f_prev on every axis and its unmet is the real one
        tau = self._tau
        np.dot(self.B_act, self.du, out=tau)
        df = f_prev - f_trim
        for r in range(6):
            tau[r] -= self._d_prev[r] - self._d_trim[r] - bf[r] * df
        p = self._pref
        for j in range(self._a_lq.shape[0]):
            p[self._a_lq[j]] = ut[self._act_lq[j]] + self.du[j]
        p[self._a_flap] = f_trim
        a = al.allocate_effect(tau, p, self._u_alloc, dt)
        u = a.u
        # the virtual elevons the LQ commanded in effect: real plus the
        # symmetric elevon of the flap's real moment over its trim
        curve_at(self._fcurve, self._fgrid, u[self._a_flap], self._d_cmd, None)
        m = self._m
        m_el = self.B_act[m, self._i_el] + self.B_act[m, self._i_er]
        fe = (self._d_cmd[m] - self._d_trim[m]) / m_el if m_el != 0.0 else 0.0
        np.take(u, self._a_lq, out=self._u_lq)
        self._u_lq[self._i_el] += fe
        self._u_lq[self._i_er] += fe
        return a

    def _unmet_flags(self, unmet: np.ndarray) -> None:
        w = self._axis_w
        lon = False
        for i in self._lon:
            if abs(unmet[i]) * w[i] > 1.0:
                lon = True
        lat = False
        for i in self._lat:
            if abs(unmet[i]) * w[i] > 1.0:
                lat = True
        self.hold_lon = lon
        self.hold_lat = lat
        self.saturated = lon or lat

    # ------------------------------------------------------------ advance
    def advance(self, dt: float) -> None:
        """The servo model and the engine-lag estimate from what was commanded, then
        the integrators (:meth:`ControllerBase.advance`)."""
        if self.act_model is not None:
            self._servo_step(dt)
        # engine-lag estimate from what was commanded (exact first-order step)
        thr = self.u_cmd[self._thr]
        if self.tau_e > 0:
            self.thr_est += (thr - self.thr_est) * (1.0 - math.exp(-dt / self.tau_e))
        else:
            self.thr_est = thr
        super().advance(dt)

    def _servo_step(self, dt: float) -> None:
        if self._act_phi is None or self._act_dt != dt:
            from flightsw.control.lq import zoh

            wn, z = self.act_model
            A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * z * wn]])
            B = np.array([[0.0], [wn * wn]])
            self._act_phi, g = zoh(A, B, dt)
            self._act_gam = g[:, 0].copy()
            self._act_dt = dt
        ph, g = self._act_phi, self._act_gam
        for j in range(self.act.shape[0]):
            p, v, c = self.act[j, 0], self.act[j, 1], self._v_cmd[j]
            self.act[j, 0] = ph[0, 0] * p + ph[0, 1] * v + g[0] * c
            self.act[j, 1] = ph[1, 0] * p + ph[1, 1] * v + g[1] * c
