"""Commander: arming and flight modes, a pure state machine.

Modes (``MODE_NAMES`` is the contract for logs and telemetry)::

    standby    disarmed, outputs safe
    mission    flying the loaded mission
    hold       holding altitude, airspeed and heading captured at entry
    terminate  the flight-termination output set from config (latched)

Armed means "not in standby": arming enters ``mission`` or ``hold``, and the
only way back to ``standby`` is a disarm. In ``standby`` a mode change to
``mission`` or ``hold`` selects the mode the next arm engages (a ground
station's "start mission" sets the mode, then arms); the selection is not a
transition, and an arm or a disarm clears it. Every command returns a
:class:`CommandResult` whose code has the value of MAVLink's ``MAV_RESULT``.

Nothing here does I/O or reads a clock: time ``t`` is an argument of every
call. A command validates against the state as it will be once every accepted
request is applied and queues its change; the change takes effect at the next
:meth:`Commander.tick`, which the vehicle calls first thing in each control
tick. A tick with nothing queued does not allocate; reasons and transition
records are made only on the command path. Commands may come from another
thread (the ground link in real time): the queue is guarded by a lock the
per-tick path takes only when something is queued.

Failsafes (:meth:`Commander.failsafe`) carry an action ordered by severity,
``none < hold < terminate``. The level in force only rises; it falls only by
an explicit :meth:`Commander.failsafe_clear` (the failsafe state machine,
:mod:`flightsw.failsafe`, owns the sources and their set and clear
conditions). While a hold or worse is in force ``mission`` is refused and an
arm enters ``hold``; a terminate in force refuses an arm.

See ``docs/commander.md`` for the state diagram and the config keys.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass, replace
from enum import IntEnum
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from src_common.config import Section, config_dir, load_yaml
from src_common.state import ACT_NAMES, N_ACT, NAV_ALT, NAV_VT

if TYPE_CHECKING:
    from flightsw.prearm import PrearmReport

DEG = math.pi / 180.0


class Mode(IntEnum):
    STANDBY = 0
    MISSION = 1
    HOLD = 2
    TERMINATE = 3


MODE_NAMES = ("standby", "mission", "hold", "terminate")


class ResultCode(IntEnum):
    """Command outcome; the values are MAVLink's ``MAV_RESULT``."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1  # valid, but not in this state (arm first, land first, ...)
    DENIED = 2  # refused by a rule (latched terminate, standby by set_mode, no confirm)
    UNSUPPORTED = 3  # unknown mode or source
    FAILED = 4  # for the link: the command was accepted but could not be carried out


class FailsafeAction(IntEnum):
    """Failsafe actions in order of severity."""

    NONE = 0
    HOLD = 1
    TERMINATE = 2


ACTION_NAMES = ("none", "hold", "terminate")


class Cause(IntEnum):
    """What made a transition (machine-readable beside the text)."""

    ARM = 0
    DISARM = 1
    FORCED_DISARM = 2
    COMMAND = 3
    MISSION_FINISHED = 4
    FAILSAFE = 5
    FAILSAFE_CLEAR = 6
    RESET = 7


def mode_from_name(name: str) -> Mode:
    """The mode called ``name`` (one of :data:`MODE_NAMES`); ValueError otherwise."""
    try:
        return Mode(MODE_NAMES.index(name.strip().lower()))
    except ValueError:
        raise ValueError(f"unknown mode {name!r}; expected one of {MODE_NAMES}") from None


@dataclass(frozen=True, slots=True)
class CommandResult:
    """The answer to one command. ``accepted`` is False when nothing changed."""

    accepted: bool
    code: ResultCode
    reason: str


@dataclass(frozen=True, slots=True)
class CommanderState:
    """The commander's whole state (immutable; a transition makes a new one)."""

    mode: Mode = Mode.STANDBY
    mode_since_t: float = 0.0
    failsafe: FailsafeAction = FailsafeAction.NONE
    failsafe_reason: str = ""
    cause: str = "startup"
    #: in standby: the mode the next arm engages, selected by set_mode
    #: (STANDBY: none selected, the configured ``on_arm``)
    arm_mode: Mode = Mode.STANDBY

    @property
    def armed(self) -> bool:
        return self.mode != Mode.STANDBY


@dataclass(frozen=True, slots=True)
class Transition:
    """One applied change: mode (possibly unchanged) and the failsafe level in force.

    ``t`` is the tick at which it took effect, ``t_request`` when it was asked
    for; ``seq`` counts transitions from 1 so a reader can ask for the new ones.
    """

    seq: int
    t: float
    t_request: float
    from_mode: Mode
    to_mode: Mode
    failsafe: FailsafeAction
    kind: Cause
    cause: str

    def __str__(self) -> str:
        return (f"{self.t:.2f} s: {MODE_NAMES[self.from_mode]} -> "
                f"{MODE_NAMES[self.to_mode]} ({self.cause})")


class TickStatus:
    """What :meth:`Commander.tick` returns: the commander's own object, updated in place.

    Valid until the next tick (like the HAL's nav buffer); copy fields to keep them.
    ``changed`` is True on the one tick where the mode differs from the last
    tick's (guidance and the controller re-anchor on it).
    """

    __slots__ = ("mode", "armed", "changed", "mode_since_t", "seq", "failsafe")

    def __init__(self) -> None:
        self.mode = Mode.STANDBY
        self.armed = False
        self.changed = False
        self.mode_since_t = 0.0
        self.seq = 0
        self.failsafe = FailsafeAction.NONE


# ------------------------------------------------------------------------ config


@dataclass(frozen=True)
class InAirConfig:
    min_airspeed_m_s: float
    min_height_m: float
    ground_altitude_m: float


@dataclass(frozen=True)
class CommanderConfig:
    source: str
    on_arm: Mode  # MISSION (when the mission is valid, else HOLD) or HOLD
    in_air: InAirConfig
    termination_outputs: np.ndarray  # (5,) actuator order, rad and throttle 0..1, read-only
    history: int


_TERMINATION_KEYS = tuple(f"{n}_deg" for n in ACT_NAMES[:-1]) + ("throttle",)



def default_vehicle_config() -> Path:
    """``config/vehicle.yaml``."""
    return config_dir() / "vehicle.yaml"


def parse_commander_config(data: dict[str, Any], path: str | Path = "<dict>") -> CommanderConfig:
    """Validate the ``commander:`` section of a vehicle config mapping."""
    sec = Section(data, path).section("commander")
    sec.only(("on_arm", "in_air", "termination", "history"))
    on_arm = sec.str("on_arm", choices=("mission", "hold"))
    ia = sec.section("in_air")
    ia.only(("min_airspeed_m_s", "min_height_m", "ground_altitude_m"))
    in_air = InAirConfig(
        min_airspeed_m_s=ia.float("min_airspeed_m_s", positive=True),
        min_height_m=ia.float("min_height_m", positive=True),
        ground_altitude_m=ia.float("ground_altitude_m", min=-500.0, max=9000.0),
    )
    term = sec.section("termination")
    term.only(_TERMINATION_KEYS)
    out = np.empty(N_ACT)
    for i, key in enumerate(_TERMINATION_KEYS[:-1]):
        out[i] = term.float(key, min=-90.0, max=90.0) * DEG
    out[N_ACT - 1] = term.float("throttle", min=0.0, max=1.0)
    out.flags.writeable = False
    return CommanderConfig(
        source=str(path), on_arm=Mode.MISSION if on_arm == "mission" else Mode.HOLD,
        in_air=in_air, termination_outputs=out,
        history=sec.int("history", min=1),
    )


def load_commander_config(path: str | Path | None = None) -> CommanderConfig:
    """Load the ``commander:`` section of ``config/vehicle.yaml`` (or ``path``)."""
    p = default_vehicle_config() if path is None else Path(path)
    return parse_commander_config(load_yaml(p), p)


# ------------------------------------------------------------------------ in air


def in_air(airspeed_m_s: float, height_m: float, cfg: InAirConfig) -> bool:
    """Flying: airspeed or height above ground above its minimum.

    Unknown (non-finite) inputs count as flying, so that bad nav can never make
    a plain disarm look safe.
    """
    if not (math.isfinite(airspeed_m_s) and math.isfinite(height_m)):
        return True
    return airspeed_m_s > cfg.min_airspeed_m_s or height_m > cfg.min_height_m


def in_air_nav(nav: np.ndarray, cfg: InAirConfig, ground_altitude_m: float | None = None) -> bool:
    """:func:`in_air` from a nav vector (:mod:`src_common.state` layout).

    ``ground_altitude_m`` defaults to the configured ground elevation.
    """
    g = cfg.ground_altitude_m if ground_altitude_m is None else ground_altitude_m
    return in_air(float(nav[NAV_VT]), float(nav[NAV_ALT]) - g, cfg)


# ------------------------------------------------------------------- commander

_ACC = ResultCode.ACCEPTED
_TMP = ResultCode.TEMPORARILY_REJECTED
_DEN = ResultCode.DENIED

# Constant answers, so that a refused or no-op command allocates nothing.
R_ALREADY_ARMED = CommandResult(False, _ACC, "already armed")
R_ALREADY_DISARMED = CommandResult(False, _ACC, "already disarmed")
R_IN_AIR = CommandResult(False, _TMP, "in the air: use a forced disarm")
R_TERMINATE_LATCHED = CommandResult(
    False, _DEN, "terminate is latched: only a disarm on the ground leaves it")
R_STANDBY_BY_DISARM = CommandResult(False, _DEN, "standby only by disarm")
R_NO_MISSION = CommandResult(False, _TMP, "no valid mission loaded")
R_NEEDS_CONFIRM = CommandResult(False, _DEN, "terminate needs confirm")
R_NOT_IN_MISSION = CommandResult(False, _DEN, "not in mission mode")
R_NOT_ESCALATION = CommandResult(False, _ACC, "failsafe: not an escalation (ignored)")
R_SAME_REASON = CommandResult(False, _ACC, "failsafe: the same reason (ignored)")
R_NO_FAILSAFE = CommandResult(False, _ACC, "no failsafe in force")
R_ALREADY = tuple(CommandResult(False, _ACC, f"already in {n}") for n in MODE_NAMES)


class Commander:
    """Arming and modes. See the module docstring for the rules.

    Parameters
    ----------
    cfg
        From :func:`load_commander_config`.
    t0
        Start time (the ``mode_since_t`` of the initial standby).
    """

    def __init__(self, cfg: CommanderConfig, t0: float = 0.0):
        self.cfg = cfg
        self._lock = threading.Lock()
        self._state = CommanderState(mode_since_t=float(t0))
        self._next = self._state  # the state once every queued request is applied
        self._queue: list[tuple[float, Mode, Mode, FailsafeAction, Cause, str]] = []
        self._history: deque[Transition] = deque(maxlen=cfg.history)
        self._seq = 0
        self._status = TickStatus()
        self._status.mode_since_t = float(t0)

    # ---------------------------------------------------------------- reading
    @property
    def state(self) -> CommanderState:
        """The applied state (what the chain flies this tick)."""
        return self._state

    @property
    def mode(self) -> Mode:
        return self._state.mode

    @property
    def armed(self) -> bool:
        return self._state.mode != Mode.STANDBY

    @property
    def pending(self) -> bool:
        """Accepted requests wait for the next :meth:`tick`."""
        return bool(self._queue)

    @property
    def termination_outputs(self) -> np.ndarray:
        """The output set of ``terminate`` (actuator order, rad and throttle 0..1)."""
        return self.cfg.termination_outputs

    @property
    def last_seq(self) -> int:
        """Sequence number of the last applied transition (0: none yet)."""
        return self._seq

    @property
    def history(self) -> tuple[Transition, ...]:
        """The last ``cfg.history`` applied transitions, oldest first."""
        return tuple(self._history)

    def events_since(self, seq: int) -> tuple[Transition, ...]:
        """Applied transitions with a sequence number above ``seq`` still in the history."""
        return tuple(e for e in self._history if e.seq > seq)

    # ------------------------------------------------------------- per tick
    def tick(self, t: float) -> TickStatus:
        """Apply the queued requests; call first thing in every control tick.

        Returns the commander's :class:`TickStatus` (updated in place).
        """
        st = self._status
        if not self._queue:
            st.changed = False
            return st
        with self._lock:
            queue, self._queue = self._queue, []
            nxt = self._next
            prev = self._state
            for t_req, frm, to, fs, kind, cause in queue:
                self._seq += 1
                self._history.append(Transition(self._seq, t, t_req, frm, to, fs, kind, cause))
            since = t if nxt.mode != prev.mode else prev.mode_since_t
            self._state = self._next = replace(nxt, mode_since_t=since)
        st.changed = self._state.mode != prev.mode
        st.mode = self._state.mode
        st.armed = st.mode != Mode.STANDBY
        st.mode_since_t = since
        st.seq = self._seq
        st.failsafe = self._state.failsafe
        return st

    # ------------------------------------------------------------- commands
    def _queue_change(self, t: float, mode: Mode, kind: Cause, cause: str,
                      failsafe: FailsafeAction | None = None,
                      failsafe_reason: str | None = None) -> None:
        """Record a change on ``_next`` (caller holds the lock)."""
        cur = self._next
        fs = cur.failsafe if failsafe is None else failsafe
        fr = cur.failsafe_reason if failsafe_reason is None else failsafe_reason
        self._next = CommanderState(mode=mode, mode_since_t=cur.mode_since_t, failsafe=fs,
                                    failsafe_reason=fr, cause=cause)
        self._queue.append((t, cur.mode, mode, fs, kind, cause))

    def arm(self, t: float, prearm: PrearmReport) -> CommandResult:
        """Arm (engages the autopilot) if every required pre-arm check passes.

        Enters ``mission`` when ``on_arm`` is mission, the report's
        ``mission_valid`` passed and no failsafe is in force; else ``hold``.
        """
        _check_t(t)
        with self._lock:
            cur = self._next
            if cur.mode != Mode.STANDBY:
                return R_ALREADY_ARMED
            if not prearm.ok:
                return CommandResult(False, _TMP, prearm.summary)
            if cur.failsafe == FailsafeAction.TERMINATE:
                return CommandResult(False, _DEN,
                                     f"failsafe terminate in force ({cur.failsafe_reason})")
            mode = Mode.HOLD
            want = cur.arm_mode if cur.arm_mode != Mode.STANDBY else self.cfg.on_arm
            if (want == Mode.MISSION and prearm.passed("mission_valid")
                    and cur.failsafe == FailsafeAction.NONE):
                mode = Mode.MISSION
            reason = f"armed: {MODE_NAMES[mode]}"
            self._queue_change(t, mode, Cause.ARM, reason)
            return CommandResult(True, _ACC, reason)

    def disarm(self, t: float, in_air: bool, force: bool = False) -> CommandResult:
        """Disarm to ``standby``: on the ground, or in the air only when ``force``.

        ``terminate`` is latched: in the air it refuses even a forced disarm.
        """
        _check_t(t)
        with self._lock:
            cur = self._next
            if cur.mode == Mode.STANDBY:
                return R_ALREADY_DISARMED
            if in_air and cur.mode == Mode.TERMINATE:
                return R_TERMINATE_LATCHED
            if in_air and not force:
                return R_IN_AIR
            if in_air:
                kind, reason = Cause.FORCED_DISARM, "forced disarm in the air"
            elif force:
                kind, reason = Cause.FORCED_DISARM, "forced disarm"
            else:
                kind, reason = Cause.DISARM, "disarmed"
            self._queue_change(t, Mode.STANDBY, kind, reason)
            return CommandResult(True, _ACC, reason)

    def set_mode(self, t: float, mode: Mode | int, *, mission_ok: bool = False,
                 confirm: bool = False) -> CommandResult:
        """Change the flight mode.

        ``mission`` needs armed, ``mission_ok`` (a valid mission is loaded)
        and no failsafe in force; ``hold`` needs armed; ``terminate`` needs
        ``confirm``; ``standby`` only by :meth:`disarm`; nothing leaves
        ``terminate``.
        """
        _check_t(t)
        try:
            mode = Mode(mode)
        except ValueError:
            return CommandResult(False, ResultCode.UNSUPPORTED, f"unknown mode {mode!r}")
        with self._lock:
            cur = self._next
            if mode == cur.mode:
                return R_ALREADY[mode]
            if cur.mode == Mode.TERMINATE:
                return R_TERMINATE_LATCHED
            if mode == Mode.STANDBY:
                return R_STANDBY_BY_DISARM
            if mode == Mode.TERMINATE:
                if not confirm:
                    return R_NEEDS_CONFIRM
                reason = "terminate commanded"
            elif cur.mode == Mode.STANDBY:
                return self._select_arm_mode(mode, mission_ok)
            elif mode == Mode.MISSION:
                if not mission_ok:
                    return R_NO_MISSION
                if cur.failsafe != FailsafeAction.NONE:
                    return CommandResult(
                        False, _TMP, f"failsafe {ACTION_NAMES[cur.failsafe]} in force "
                        f"({cur.failsafe_reason})")
                reason = "mission commanded"
            else:
                reason = "hold commanded"
            self._queue_change(t, mode, Cause.COMMAND, reason)
            return CommandResult(True, _ACC, reason)

    def _select_arm_mode(self, mode: Mode, mission_ok: bool) -> CommandResult:
        """In standby: ``mode`` (mission or hold) is what the next arm engages
        (caller holds the lock). Not a transition: nothing is queued."""
        if mode == Mode.MISSION and not mission_ok:
            return R_NO_MISSION
        self._next = replace(self._next, arm_mode=mode)
        if not self._queue:
            self._state = self._next
        return CommandResult(True, _ACC, f"{MODE_NAMES[mode]} selected: arming engages it")

    def mission_finished(self, t: float) -> CommandResult:
        """The mission's last leg ended: ``mission`` -> ``hold`` (never a disarm)."""
        _check_t(t)
        with self._lock:
            if self._next.mode != Mode.MISSION:
                return R_NOT_IN_MISSION
            self._queue_change(t, Mode.HOLD, Cause.MISSION_FINISHED, "mission finished")
            return CommandResult(True, _ACC, "mission finished")

    def failsafe(self, t: float, action: FailsafeAction | int, reason: str) -> CommandResult:
        """Raise the failsafe level to ``action`` (only ever up) and act on it.

        ``hold``: ``mission`` -> ``hold``; ``terminate``: any armed mode ->
        ``terminate``. Disarmed, only the level is recorded (a failsafe never
        arms). A request not above the level in force is ignored.
        """
        _check_t(t)
        try:
            action = FailsafeAction(action)
        except ValueError:
            return CommandResult(False, ResultCode.UNSUPPORTED,
                                 f"unknown failsafe action {action!r}")
        with self._lock:
            cur = self._next
            # A commanded terminate is as severe as it gets: nothing escalates it.
            level = FailsafeAction.TERMINATE if cur.mode == Mode.TERMINATE else cur.failsafe
            if action <= level:
                return R_NOT_ESCALATION
            mode = cur.mode
            if action == FailsafeAction.TERMINATE and mode != Mode.STANDBY:
                mode = Mode.TERMINATE
            elif action == FailsafeAction.HOLD and mode == Mode.MISSION:
                mode = Mode.HOLD
            text = f"failsafe {ACTION_NAMES[action]}: {reason}"
            self._queue_change(t, mode, Cause.FAILSAFE, text, action, reason)
            return CommandResult(True, _ACC, text)

    def failsafe_reason_update(self, t: float, reason: str) -> CommandResult:
        """The sources in force changed at the same level (one cleared while another
        of that severity holds): the level and the mode stay, the reason is the new
        one (recorded as a transition, so the log and the ground see who holds it)."""
        _check_t(t)
        with self._lock:
            cur = self._next
            if cur.failsafe == FailsafeAction.NONE:
                return R_NO_FAILSAFE
            if reason == cur.failsafe_reason:
                return R_SAME_REASON
            text = f"failsafe {ACTION_NAMES[cur.failsafe]}: {reason}"
            self._queue_change(t, cur.mode, Cause.FAILSAFE, text, cur.failsafe, reason)
            return CommandResult(True, _ACC, text)

    def failsafe_clear(self, t: float, reason: str) -> CommandResult:
        """The failsafe conditions are gone: level back to none; the mode stays."""
        _check_t(t)
        with self._lock:
            cur = self._next
            if cur.failsafe == FailsafeAction.NONE:
                return R_NO_FAILSAFE
            text = f"failsafe cleared: {reason}"
            self._queue_change(t, cur.mode, Cause.FAILSAFE_CLEAR, text,
                               FailsafeAction.NONE, "")
            return CommandResult(True, _ACC, text)

    def reset(self, t: float, reason: str = "reset") -> None:
        """Back to standby with no failsafe at once (a simulator reset, not a flight event)."""
        _check_t(t)
        with self._lock:
            prev = self._state
            self._queue = []
            self._seq += 1
            self._history.append(Transition(self._seq, t, t, prev.mode, Mode.STANDBY,
                                            FailsafeAction.NONE, Cause.RESET, reason))
            self._state = self._next = CommanderState(mode_since_t=t, cause=reason)
        st = self._status
        st.changed = prev.mode != Mode.STANDBY
        st.mode, st.armed, st.mode_since_t = Mode.STANDBY, False, t
        st.seq, st.failsafe = self._seq, FailsafeAction.NONE


def _check_t(t: float) -> None:
    if not math.isfinite(t):
        raise ValueError(f"commander: time must be finite, got {t!r}")
