"""Health monitor: one health word and its edge events, from a low-rate task.

The ``health_report`` task (1 Hz, ``config/executive.yaml``) gathers what the
rest of the vehicle counts (:func:`collect_inputs`): the executive's task
check-ins and states (:meth:`Executive.health`), its slips, per-task overruns
and chain state; the nav gate's phase, dropouts and out-of-envelope samples
(:mod:`flightsw.navgate`); the simulator link of the SITL binding; and the
allocator's unmet demand, counted per control tick by an
:class:`UnmetCounter`. :meth:`HealthMonitor.update` turns them into a
``uint32`` health word of the flags below and reports each flag that was set
or cleared since the last update as a :class:`HealthEvent` (edges only), for
the commander to act on and telemetry to report.

Counters are monotonic everywhere (the executive's, the gate's, the HAL's,
:class:`UnmetCounter`); the monitor keeps the values it saw last and judges
the increments over each interval, so no other thread ever resets anything.
A counter that went backwards (a re-created component) counts from zero.

String formatting is allowed here (one update a second, off the control
tick); the per-tick part is :meth:`UnmetCounter.add`, which allocates
nothing.

Flags (bit: name: set while, during the interval since the last update)::

     0  TASK_STALE           a task has not checked in (stale, or never ran)
     1  TASK_FAULT           a task is isolated or restarting after a fault
     2  TASK_UNBOUND         a configured task has no function bound
     3  CHAIN_FAULT          the control chain is down (outputs at failsafe)
     4  NAV_DROPOUT          the nav gate is in a dropout, or one started
     5  NAV_TIMEOUT          no good nav for the gate's timeout (or none yet)
     6  NAV_OUT_OF_ENVELOPE  a nav sample outside the envelope
     7  SLIPS                more executive slips than health.max_slips_per_update
     8  OVERRUNS             more task overruns than health.max_overruns_per_update
     9  SIM_LINK             the simulator link is down, or was lost
    10  ALLOC_UNMET          demand unmet on more than health.max_unmet_fraction of ticks
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from src_common.config import ConfigError, Section, config_dir, load_yaml

TASK_STALE = 1 << 0
TASK_FAULT = 1 << 1
TASK_UNBOUND = 1 << 2
CHAIN_FAULT = 1 << 3
NAV_DROPOUT = 1 << 4
NAV_TIMEOUT = 1 << 5
NAV_OUT_OF_ENVELOPE = 1 << 6
SLIPS = 1 << 7
OVERRUNS = 1 << 8
SIM_LINK = 1 << 9
ALLOC_UNMET = 1 << 10

#: flag names by bit position (the contract for logs and telemetry)
FLAG_NAMES = ("task_stale", "task_fault", "task_unbound", "chain_fault", "nav_dropout",
              "nav_timeout", "nav_out_of_envelope", "slips", "overruns", "sim_link",
              "alloc_unmet")
ALL_FLAGS = (1 << len(FLAG_NAMES)) - 1

# nav gate phases (flightsw.navgate.NavPhase), not imported so that this module
# stays importable on its own
_PHASE_OK, _PHASE_COAST, _PHASE_TIMEOUT = 0, 1, 2
_PHASE_NAMES = ("ok", "coast", "timeout")


def flag_name(flag: int) -> str:
    """Name of a single flag bit."""
    if flag <= 0 or flag & (flag - 1) or flag > ALL_FLAGS:
        raise ValueError(f"not a single health flag: {flag!r}")
    return FLAG_NAMES[flag.bit_length() - 1]


def flag_names(word: int) -> list[str]:
    """Names of the flags set in a health word, lowest bit first."""
    return [n for i, n in enumerate(FLAG_NAMES) if word & (1 << i)]


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class HealthConfig:
    source: str
    max_slips_per_update: int
    max_overruns_per_update: int
    max_unmet_fraction: float
    history: int


def parse_health_config(data: dict[str, Any], path: str | Path = "<dict>") -> HealthConfig:
    """Validate the ``health:`` section of a vehicle config mapping."""
    sec = Section(data, path).section("health")
    allowed = ("max_slips_per_update", "max_overruns_per_update", "max_unmet_fraction",
               "history")
    for k in sec.data:
        if k not in allowed:
            raise ConfigError(path, sec._key(str(k)), f"unknown key; expected one of {allowed}")
    return HealthConfig(
        source=str(path),
        max_slips_per_update=sec.int("max_slips_per_update", min=0),
        max_overruns_per_update=sec.int("max_overruns_per_update", min=0),
        max_unmet_fraction=sec.float("max_unmet_fraction", min=0.0, max=1.0),
        history=sec.int("history", min=1),
    )


def load_health_config(path: str | Path | None = None) -> HealthConfig:
    """The ``health:`` section of ``config/vehicle.yaml`` (or ``path``).

    Raises
    ------
    ConfigError
        Missing or malformed; the message names the file and the key.
    """
    p = config_dir() / "vehicle.yaml" if path is None else Path(path)
    return parse_health_config(load_yaml(p), p)


# --------------------------------------------------------------------------- inputs


class UnmetCounter:
    """Per-tick count of control ticks whose demand the allocator left unmet.

    The chain calls :meth:`add` once per control tick with the controller's
    ``saturated``; the health task reads the two monotonic totals. Only the
    chain writes, so no lock is needed; a read between the two increments is
    off by one tick at most.
    """

    __slots__ = ("ticks", "unmet")

    def __init__(self) -> None:
        self.ticks = 0
        self.unmet = 0

    def add(self, unmet: bool) -> None:
        self.ticks += 1
        if unmet:
            self.unmet += 1


@dataclass(frozen=True)
class HealthInputs:
    """Everything one update judges; plain values (``collect_inputs`` gathers them).

    Counters are totals since start (monotonic). ``link_up``/``link_losses``
    are None for a HAL without a simulator link.
    """

    task_health: Mapping[str, str] = field(default_factory=dict)
    slips: int = 0
    overruns: Mapping[str, int] = field(default_factory=dict)
    chain_ok: bool = True
    nav_phase: int = _PHASE_OK
    nav_status: str = "ok"
    nav_dropout_s: float = 0.0
    nav_ever_good: bool = True
    nav_dropouts: int = 0
    nav_out_of_envelope: int = 0
    nav_envelope: tuple[str, ...] = ()
    link_up: bool | None = None
    link_losses: int | None = None
    control_ticks: int = 0
    unmet_ticks: int = 0


def collect_inputs(executive: Any = None, navgate: Any = None, hal: Any = None,
                   unmet: UnmetCounter | None = None) -> HealthInputs:
    """Read the inputs of one update from the live objects (any may be None).

    ``executive`` is a :class:`flightsw.executive.Executive`, ``navgate`` a
    :class:`flightsw.navgate.NavGate`, ``hal`` any HAL (the SITL binding has
    ``link_ok`` and ``link_losses``; other bindings have no simulator link).
    """
    kw: dict[str, Any] = {}
    if executive is not None:
        kw.update(task_health=executive.health(), slips=int(executive.slips),
                  overruns={n: int(t.overruns) for n, t in executive.tasks.items()},
                  chain_ok=bool(executive.chain_ok))
    if navgate is not None:
        from flightsw.navgate import STATUS_NAMES, envelope_names

        kw.update(nav_phase=int(navgate.phase), nav_status=STATUS_NAMES[int(navgate.status)],
                  nav_dropout_s=float(navgate.dropout_s), nav_ever_good=bool(navgate.ever_good),
                  nav_dropouts=int(navgate.dropouts),
                  nav_out_of_envelope=int(navgate.out_of_envelope),
                  nav_envelope=tuple(envelope_names(navgate.envelope_bits)))
    if hal is not None and hasattr(hal, "link_losses"):
        kw.update(link_up=bool(getattr(hal, "link_ok", True)),
                  link_losses=int(hal.link_losses))
    if unmet is not None:
        kw.update(control_ticks=unmet.ticks, unmet_ticks=unmet.unmet)
    return HealthInputs(**kw)


# --------------------------------------------------------------------------- monitor


class HealthEvent(NamedTuple):
    """A flag set or cleared at update time ``t``."""

    t: float
    flag: int
    set: bool
    detail: str

    @property
    def name(self) -> str:
        return flag_name(self.flag)


def _delta(now: int, before: int) -> int:
    return now - before if now >= before else now


class HealthMonitor:
    """The health word and its edge events (pure: time and inputs are arguments).

    Parameters
    ----------
    config
        ``load_health_config()`` by default.

    Attributes
    ----------
    word : int
        The current health word (``uint32`` bit flags, 0 when all is well).
    details : dict[int, str]
        For each flag set, why (as of the last update).
    events : deque[HealthEvent]
        The last ``health.history`` events.
    last_events : tuple[HealthEvent, ...]
        The events of the last update.
    updates : int
        Updates so far.
    """

    def __init__(self, config: HealthConfig | None = None):
        self.cfg = config if config is not None else load_health_config()
        self.word = 0
        self.details: dict[int, str] = {}
        self.events: deque[HealthEvent] = deque(maxlen=self.cfg.history)
        self.last_events: tuple[HealthEvent, ...] = ()
        self.event_count = 0  # events so far (``events`` keeps the last ``history``)
        self.updates = 0
        self._t_prev: float | None = None
        self._prev: HealthInputs = HealthInputs()

    def update(self, t: float, inputs: HealthInputs) -> int:
        """Judge one interval; returns the new health word.

        Parameters
        ----------
        t
            Flight-software time of the update, s.
        inputs
            This update's :class:`HealthInputs` (:func:`collect_inputs`).
        """
        cfg = self.cfg
        prev = self._prev
        now: dict[int, str] = {}
        dt = None if self._t_prev is None else t - self._t_prev
        span = f" in {dt:.1f} s" if dt is not None else " since start"

        by_state: dict[str, list[str]] = {}
        for name, st in inputs.task_health.items():
            by_state.setdefault(st, []).append(name)

        def listed(*states: str) -> str:
            return "; ".join(f"{s.replace('_', ' ')}: {', '.join(sorted(by_state[s]))}"
                             for s in states if s in by_state)

        if "stale" in by_state or "never_ran" in by_state:
            now[TASK_STALE] = listed("stale", "never_ran")
        if "isolated" in by_state or "restarting" in by_state:
            now[TASK_FAULT] = listed("isolated", "restarting")
        if "unbound" in by_state:
            now[TASK_UNBOUND] = listed("unbound")
        if not inputs.chain_ok:
            now[CHAIN_FAULT] = "control chain down: outputs at failsafe"

        new_drop = _delta(inputs.nav_dropouts, prev.nav_dropouts)
        if inputs.nav_phase != _PHASE_OK or new_drop:
            phase = _PHASE_NAMES[inputs.nav_phase] if 0 <= inputs.nav_phase < 3 else "?"
            now[NAV_DROPOUT] = (f"nav {phase} ({inputs.nav_status}), {new_drop} "
                                f"dropout(s){span}")
        if inputs.nav_phase == _PHASE_TIMEOUT:
            now[NAV_TIMEOUT] = (f"no good nav for {inputs.nav_dropout_s:.2f} s"
                                if inputs.nav_ever_good else "no good nav sample yet")
        n_env = _delta(inputs.nav_out_of_envelope, prev.nav_out_of_envelope)
        if n_env or inputs.nav_status == "out_of_envelope":
            lim = ", ".join(inputs.nav_envelope) or "now inside"
            now[NAV_OUT_OF_ENVELOPE] = f"{n_env} nav sample(s) outside the envelope{span} ({lim})"

        slips = _delta(inputs.slips, prev.slips)
        if slips > cfg.max_slips_per_update:
            now[SLIPS] = f"{slips} slip(s){span} (limit {cfg.max_slips_per_update})"
        over = {n: _delta(v, prev.overruns.get(n, 0)) for n, v in inputs.overruns.items()}
        n_over = sum(over.values())
        if n_over > cfg.max_overruns_per_update:
            now[OVERRUNS] = (f"{n_over} overrun(s){span} (limit {cfg.max_overruns_per_update}): "
                             + ", ".join(f"{n} {k}" for n, k in sorted(over.items()) if k))

        if inputs.link_up is not None or inputs.link_losses is not None:
            lost = _delta(inputs.link_losses or 0, prev.link_losses or 0)
            if inputs.link_up is False or lost:
                state = "down" if inputs.link_up is False else "up"
                now[SIM_LINK] = f"simulator link {state}, lost {lost} time(s){span}"

        ticks = _delta(inputs.control_ticks, prev.control_ticks)
        unmet = _delta(inputs.unmet_ticks, prev.unmet_ticks)
        frac = unmet / ticks if ticks > 0 else 0.0
        if frac > cfg.max_unmet_fraction:
            now[ALLOC_UNMET] = (f"demand unmet on {100 * frac:.1f} % of {ticks} ticks "
                                f"(limit {100 * cfg.max_unmet_fraction:g} %)")

        word = 0
        for f in now:
            word |= f
        events = []
        changed = word ^ self.word
        for i in range(len(FLAG_NAMES)):
            f = 1 << i
            if changed & f:
                ev = HealthEvent(t, f, bool(word & f), now.get(f, "cleared"))
                events.append(ev)
                self.events.append(ev)
                self.event_count += 1
        self.word = word
        self.details = now
        self.last_events = tuple(events)
        self.updates += 1
        self._t_prev = t
        self._prev = inputs
        return word

    def flags(self) -> list[str]:
        """Names of the flags set now."""
        return flag_names(self.word)
