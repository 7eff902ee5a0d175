"""Failsafes: which conditions are in force and what the commander must do, a pure state machine.

The detectors live where their data is (the ground link's last heartbeat,
the nav gate, the executive's chain state, the stuck-surface detector of the
control chain); each gives one boolean per control tick, its *raw
condition*. :class:`FailsafeMachine` turns the raw conditions into the
failsafe sources *in force* and their action level, with explicit set and
clear rules per source:

- a source is **set** once its raw condition has held for ``trigger_s``
  (the detector's own timeout is the main delay: the ground link is lost
  only after ``link_lost.timeout_s`` without a heartbeat, and only once a
  first heartbeat was seen);
- it is **cleared** once the raw condition has been false for ``clear_s``;
- the action level in force is the most severe action of the sources set
  (``none < hold < terminate``, :class:`flightsw.commander.FailsafeAction`).

Every set and clear is a :class:`FailsafeEvent` (kept in
:attr:`FailsafeMachine.events`, counted by :attr:`FailsafeMachine.event_count`)
that the vehicle hands to the commander (a rise of the level is a
``Commander.failsafe``; a fall is a ``Commander.failsafe_clear`` and, when
some source is still set, the lower level again), to the flight log (the
record's ``failsafe`` and ``failsafe_flags`` fields) and to the ground link
(a STATUSTEXT each).

Nothing here reads a clock or does I/O; ``t`` is an argument. A tick where
nothing changes and no timer runs allocates nothing (one integer compare).
The commander's own rules still apply on top: its level only rises until a
clear, and ``terminate`` is latched in the air.

See ``docs/failsafe.md`` for the sources, their detectors and the config.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from flightsw.commander import ACTION_NAMES, FailsafeAction
from src_common.config import Section, config_dir, load_yaml

#: Failsafe sources in bit order (the record's ``failsafe_flags``): the contract
#: for logs and telemetry.
SOURCES = ("link_lost", "nav_lost", "task_fault", "surface_stuck")
LINK_LOST, NAV_LOST, TASK_FAULT, SURFACE_STUCK = (1 << i for i in range(len(SOURCES)))

#: What each source means (for the docs, the log reader and STATUSTEXT).
SOURCE_TEXT = {
    "link_lost": "ground link lost (no ground-station heartbeat)",
    "nav_lost": "nav input lost (the nav gate's timeout; a stale simulator is one)",
    "task_fault": "control chain down (a chain task isolated by the executive)",
    "surface_stuck": "a control surface stuck (re-allocated around it)",
}


def source_names(mask: int) -> list[str]:
    """Names of the sources set in ``mask``, lowest bit first."""
    return [n for i, n in enumerate(SOURCES) if mask >> i & 1]


@dataclass(frozen=True)
class SourceConfig:
    """One source: its action and its set/clear delays (s)."""

    name: str
    action: FailsafeAction
    trigger_s: float
    clear_s: float


@dataclass(frozen=True)
class FailsafeConfig:
    source: str
    sources: tuple[SourceConfig, ...]  # in :data:`SOURCES` order
    #: no ground-station heartbeat this long (after a first one): link_lost's raw condition
    link_timeout_s: float
    history: int

    def action(self, name: str) -> FailsafeAction:
        return self.sources[SOURCES.index(name)].action


def parse_failsafe_config(data: dict[str, Any], path: str | Path = "<dict>",
                          nav_action: str | None = None) -> FailsafeConfig:
    """Validate the ``failsafe:`` section of a vehicle config mapping.

    ``nav_lost`` takes no ``action`` key: its action is the nav gate's
    (``navgate.action``: ``terminate``, or ``hold_trim``, a hold), passed as
    ``nav_action`` (default: read from the same mapping's ``navgate:``).
    """
    sec = Section(data, path).section("failsafe")
    sec.only(SOURCES + ("history",))
    if nav_action is None:
        nav_action = Section(data, path).section("navgate").str(
            "action", choices=("terminate", "hold_trim"))
    out = []
    link_timeout = math.inf
    for name in SOURCES:
        s = sec.section(name)
        keys = ("trigger_s", "clear_s") + (() if name == "nav_lost" else ("action",))
        if name == "link_lost":
            keys += ("timeout_s",)
        s.only(keys)
        if name == "nav_lost":
            action = (FailsafeAction.TERMINATE if nav_action == "terminate"
                      else FailsafeAction.HOLD)
        else:
            action = FailsafeAction(ACTION_NAMES.index(s.str("action", choices=ACTION_NAMES)))
        if name == "link_lost":
            link_timeout = s.float("timeout_s", positive=True)
        out.append(SourceConfig(name, action, s.float("trigger_s", min=0.0),
                                s.float("clear_s", min=0.0)))
    return FailsafeConfig(str(path), tuple(out), link_timeout, sec.int("history", min=1))


def default_vehicle_config() -> Path:
    return config_dir() / "vehicle.yaml"


def load_failsafe_config(path: str | Path | None = None) -> FailsafeConfig:
    """The ``failsafe:`` section of ``config/vehicle.yaml`` (or ``path``)."""
    p = default_vehicle_config() if path is None else Path(path)
    return parse_failsafe_config(load_yaml(p), p)


class FailsafeEvent(NamedTuple):
    """One set or clear of a source, and the action level before and after it.

    ``seq`` counts events from 1 (a reader on another thread asks for the ones
    after the last it saw: :meth:`FailsafeMachine.events_since`)."""

    seq: int
    t: float
    source: str
    set: bool
    level_before: FailsafeAction
    level: FailsafeAction
    detail: str

    def __str__(self) -> str:
        what = "set" if self.set else "cleared"
        return (f"{self.t:.2f} s: failsafe {self.source} {what} ({self.detail}); "
                f"action {ACTION_NAMES[self.level]}")


def link_lost(heartbeat_age_s: float, timeout_s: float) -> bool:
    """The ground link's raw condition: a heartbeat was seen once, none for ``timeout_s``.

    ``heartbeat_age_s`` is the time since the last ground-station heartbeat,
    ``inf`` until the first: a vehicle flying without a ground station never
    loses a link it never had.
    """
    return math.isfinite(heartbeat_age_s) and heartbeat_age_s > timeout_s


class FailsafeMachine:
    """The failsafe sources in force from their raw conditions (see the module docstring).

    Parameters
    ----------
    cfg
        From :func:`load_failsafe_config`.
    """

    def __init__(self, cfg: FailsafeConfig):
        self.cfg = cfg
        n = len(SOURCES)
        self._trigger = tuple(s.trigger_s for s in cfg.sources)
        self._clear = tuple(s.clear_s for s in cfg.sources)
        self._actions = tuple(s.action for s in cfg.sources)
        self.active = 0  # sources in force (bit mask, :data:`SOURCES` order)
        self.level = FailsafeAction.NONE
        self._raw = 0
        # time since which each source's raw condition has differed from its
        # state (nan: it does not differ)
        self._since = [math.nan] * n
        self._pending = 0  # sources whose raw condition differs from their state
        self.events: deque[FailsafeEvent] = deque(maxlen=cfg.history)
        self.event_count = 0
        self.details = [""] * n  # the detector's text at the last set of each source

    def update(self, t: float, raw: int, detail=None) -> bool:
        """One evaluation at time ``t`` with the raw conditions ``raw`` (bit mask).

        ``detail(name) -> str`` gives the detector's text for a source being
        set or cleared (called only then). Returns True when a source was set
        or cleared (new :attr:`events`).
        """
        if raw == self._raw and not self._pending:
            return False  # steady: nothing to time
        if not math.isfinite(t):
            raise ValueError(f"failsafe: time must be finite, got {t!r}")
        for i in range(len(SOURCES)):
            if self._since[i] > t:  # time moved back (a simulator reset)
                self._since[i] = t
        changed_raw = raw ^ self._raw
        self._raw = raw
        if changed_raw:
            diff = raw ^ self.active
            for i in range(len(SOURCES)):
                b = 1 << i
                if not changed_raw & b:
                    continue
                if diff & b:  # now differs from the state: its timer starts
                    self._since[i] = t
                    self._pending |= b
                else:  # back to the state before its timer ran out
                    self._since[i] = math.nan
                    self._pending &= ~b
        fired = False
        if self._pending:
            for i in range(len(SOURCES)):
                b = 1 << i
                if not self._pending & b:
                    continue
                setting = bool(raw & b)
                delay = self._trigger[i] if setting else self._clear[i]
                if t - self._since[i] >= delay:
                    self._pending &= ~b
                    self._since[i] = math.nan
                    self._apply(t, i, setting, detail)
                    fired = True
        return fired

    def _apply(self, t: float, i: int, setting: bool, detail) -> None:
        name = SOURCES[i]
        before = self.level
        if setting:
            self.active |= 1 << i
        else:
            self.active &= ~(1 << i)
        level = FailsafeAction.NONE
        for k in range(len(SOURCES)):
            if self.active >> k & 1 and self._actions[k] > level:
                level = self._actions[k]
        self.level = level
        text = str(detail(name)) if detail is not None else ""
        if setting:
            self.details[i] = text
        elif not text:
            text = "condition gone"
        # appended whole, then counted: a reader selecting by seq sees each once
        self.events.append(FailsafeEvent(self.event_count + 1, float(t), name, setting,
                                         before, level, text))
        self.event_count += 1

    def set_action(self, name: str, action: FailsafeAction) -> None:
        """Change a source's action (the nav gate's action when the gate is
        replaced); the level in force follows at the next set or clear."""
        i = SOURCES.index(name)
        acts = list(self._actions)
        acts[i] = FailsafeAction(action)
        self._actions = tuple(acts)

    def events_since(self, seq: int) -> tuple[FailsafeEvent, ...]:
        """The events with a sequence number above ``seq`` still in the history
        (thread-safe against one writer: the copy is one C-level operation)."""
        if self.event_count <= seq or not self.events:
            return ()
        return tuple(e for e in tuple(self.events) if e.seq > seq)

    def reason(self) -> str:
        """The sources in force with their detectors' texts (for the commander)."""
        return "; ".join(f"{n}: {self.details[i]}" if self.details[i] else n
                         for i, n in enumerate(SOURCES) if self.active >> i & 1)
