"""Pre-arm checks: pure functions over plain inputs, each failure named.

Each check returns a :class:`Check` ``(name, ok, detail)``: the name is one of
:data:`CHECK_NAMES`, the detail one line saying what was found (on failure,
what is wrong and what was expected). :func:`run_prearm` runs them all on the
vehicle's inputs and returns a :class:`PrearmReport`; the checks listed in
``prearm.required`` (``config/vehicle.yaml``) block an arm, the others are
reported only.

Nothing here does I/O: the caller reads the HAL, the schedule and the mission
and passes what it found.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from flightsw.navgate import Envelope, parse_envelope
from src_common.config import ConfigError, Section, config_dir, load_yaml
from src_common.state import NAV_ALPHA, NAV_ALT, NAV_MACH, NAV_NAMES, NAV_QBAR, NAV_X, PHI

DEG = math.pi / 180.0

CHECK_NAMES = ("nav_valid", "schedule_loaded", "outputs_present", "mission_valid", "in_envelope")


class Check(NamedTuple):
    name: str
    ok: bool
    detail: str


@dataclass(frozen=True)
class PrearmConfig:
    source: str
    required: tuple[str, ...]
    nav_max_age_s: float
    schedule_max_cl_real: float  # 1/s: stable means every blended design point is below it
    envelope: Envelope


# ------------------------------------------------------------------------ checks


def check_nav_valid(valid: bool, nav: np.ndarray, age_s: float, max_age_s: float) -> Check:
    """The nav input is flagged valid, finite where the chain reads it and no older than
    ``max_age_s``.

    The chain reads the time, the 12-state and the air data (up to dynamic
    pressure); thrust and the surface positions may be unmeasured (NaN on an
    INS that does not see them), as the nav gate also allows.
    """
    name = "nav_valid"
    if not valid:
        return Check(name, False, "nav input not valid")
    bad = np.flatnonzero(~np.isfinite(nav[:NAV_QBAR + 1]))
    if bad.size:
        return Check(name, False, f"nav not finite at index {int(bad[0])} "
                     f"({NAV_NAMES[int(bad[0])]})")
    if not math.isfinite(age_s) or age_s > max_age_s:
        return Check(name, False, f"nav {age_s:.3g} s old (limit {max_age_s:.3g} s)")
    return Check(name, True, f"nav {age_s:.3g} s old")


def _corners(grid: np.ndarray, x: float) -> tuple[int, ...]:
    """Grid indices with a non-zero weight in the schedule's linear blend at ``x``."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return (0,)
    if x >= grid[-1]:
        return (n - 1,)
    i = int(np.searchsorted(grid, x, side="right") - 1)  # grid[i] <= x < grid[i + 1]
    return (i,) if x == grid[i] else (i, i + 1)


def check_schedule_loaded(schedule: Any, alt_m: float, mach: float,
                          max_cl_real: float = 0.0) -> Check:
    """A gain schedule is loaded, covers the flight condition and is stable there.

    Stable: every design point the gains are blended from (the one to four
    grid corners around ``alt_m``, ``mach`` with a non-zero weight in
    :meth:`GainSchedule.lookup`) has its largest closed-loop real part
    (``schedule.max_cl_real``) below ``max_cl_real``.
    """
    name = "schedule_loaded"
    if schedule is None:
        return Check(name, False, "no gain schedule loaded")
    alts = np.asarray(schedule.alts, float)
    machs = np.asarray(schedule.machs, float)
    cl = np.asarray(schedule.max_cl_real, float)
    if cl.shape != (alts.size, machs.size):
        return Check(name, False, "the schedule has no closed-loop stability data "
                     "(max_cl_real); rebuild it")
    if not (math.isfinite(alt_m) and math.isfinite(mach)):
        return Check(name, False, "flight condition unknown (nav not finite)")
    if not alts[0] <= alt_m <= alts[-1]:
        return Check(name, False, f"altitude {alt_m:.0f} m outside the schedule's "
                     f"{alts[0]:.0f}..{alts[-1]:.0f} m")
    if not machs[0] <= mach <= machs[-1]:
        return Check(name, False, f"Mach {mach:.3f} outside the schedule's "
                     f"{machs[0]:.3f}..{machs[-1]:.3f}")
    worst, wi, wj = -math.inf, 0, 0
    for i in _corners(alts, alt_m):
        for j in _corners(machs, mach):
            v = float(cl[i, j])
            if not v <= worst:  # NaN counts as the worst
                worst, wi, wj = v, i, j
    where = f"{alts[wi]:.0f} m, Mach {machs[wj]:.3f}"
    if not worst < max_cl_real:
        return Check(name, False, f"closed loop not stable at the design point {where}: "
                     f"max real part {worst:.3g} 1/s (limit {max_cl_real:.3g})")
    return Check(name, True, f"stable, max real part {worst:.3g} 1/s at {where}")


def check_outputs_present(present: bool, faulted: bool = False, fault_reason: str = "",
                          output_errors: int = 0) -> Check:
    """The actuator outputs exist and report no fault and no output error."""
    name = "outputs_present"
    if not present:
        return Check(name, False, "no actuator outputs")
    if faulted:
        return Check(name, False, f"outputs latched at failsafe ({fault_reason or 'fault'})")
    if output_errors:
        return Check(name, False, f"{output_errors} output error(s)")
    return Check(name, True, "outputs present")


def check_mission_valid(mission: Any, error: str = "") -> Check:
    """A mission is loaded and parsed (``error``: why the last load failed, if it did)."""
    name = "mission_valid"
    if mission is None:
        return Check(name, False, f"mission invalid: {error}" if error else "no mission loaded")
    legs = getattr(mission, "legs", ())
    duration = float(getattr(mission, "duration_s", math.nan))
    if not legs:
        return Check(name, False, "mission has no legs")
    if not math.isfinite(duration) or duration <= 0:
        return Check(name, False, f"mission duration {duration} s")
    return Check(name, True, f"mission '{getattr(mission, 'name', '?')}': {len(legs)} legs, "
                 f"{duration:.0f} s")


def check_in_envelope(mach: float, alt_m: float, alpha_rad: float, bank_rad: float,
                      limits: Envelope) -> Check:
    """Mach, altitude and alpha inside the aero tables, bank inside its limit."""
    name = "in_envelope"
    lim = limits
    if not all(math.isfinite(v) for v in (mach, alt_m, alpha_rad, bank_rad)):
        return Check(name, False, "flight condition unknown (nav not finite)")
    if not lim.mach_min <= mach <= lim.mach_max:
        return Check(name, False, f"Mach {mach:.3f} outside {lim.mach_min:g}..{lim.mach_max:g}")
    if not lim.altitude_min_m <= alt_m <= lim.altitude_max_m:
        return Check(name, False, f"altitude {alt_m:.0f} m outside "
                     f"{lim.altitude_min_m:g}..{lim.altitude_max_m:g} m")
    if not lim.alpha_min_rad <= alpha_rad <= lim.alpha_max_rad:
        return Check(name, False, f"alpha {alpha_rad / DEG:.1f} deg outside "
                     f"{lim.alpha_min_rad / DEG:g}..{lim.alpha_max_rad / DEG:g} deg")
    if abs(bank_rad) > lim.bank_max_rad:
        return Check(name, False, f"bank {bank_rad / DEG:.1f} deg beyond "
                     f"{lim.bank_max_rad / DEG:g} deg")
    return Check(name, True, f"Mach {mach:.3f}, {alt_m:.0f} m, alpha {alpha_rad / DEG:.1f} deg")


# ------------------------------------------------------------------------ report


@dataclass(frozen=True)
class PrearmReport:
    """Every check's outcome; ``required`` are the names that block an arm."""

    checks: tuple[Check, ...]
    required: tuple[str, ...] = CHECK_NAMES

    def __iter__(self) -> Iterator[Check]:
        return iter(self.checks)

    def __len__(self) -> int:
        return len(self.checks)

    def __getitem__(self, name: str) -> Check:
        for c in self.checks:
            if c.name == name:
                return c
        raise KeyError(name)

    def passed(self, name: str) -> bool:
        """The check ran and passed (False if it is not in the report)."""
        return any(c.name == name and c.ok for c in self.checks)

    @property
    def failed_names(self) -> tuple[str, ...]:
        """Failed checks that block an arm."""
        return tuple(c.name for c in self.checks if not c.ok and c.name in self.required)

    @property
    def advisory_names(self) -> tuple[str, ...]:
        """Failed checks that are reported only."""
        return tuple(c.name for c in self.checks if not c.ok and c.name not in self.required)

    @property
    def ok(self) -> bool:
        """No required check failed (and every required check ran)."""
        ran = {c.name for c in self.checks}
        return not self.failed_names and all(n in ran for n in self.required)

    @property
    def summary(self) -> str:
        """One line: ``pre-arm ok`` or ``pre-arm failed: name: detail; ...``."""
        missing = [n for n in self.required if n not in {c.name for c in self.checks}]
        parts = [f"{c.name}: {c.detail}" for c in self.checks
                 if not c.ok and c.name in self.required]
        parts += [f"{n}: not run" for n in missing]
        adv = [f"{c.name}: {c.detail}" for c in self.checks
               if not c.ok and c.name not in self.required]
        tail = f" (advisory: {'; '.join(adv)})" if adv else ""
        if parts:
            return f"pre-arm failed: {'; '.join(parts)}{tail}"
        return f"pre-arm ok{tail}"


def run_prearm(cfg: PrearmConfig, *, nav: np.ndarray, nav_valid: bool, nav_age_s: float,
               schedule: Any, outputs_present: bool, outputs_faulted: bool = False,
               fault_reason: str = "", output_errors: int = 0, mission: Any = None,
               mission_error: str = "") -> PrearmReport:
    """Run every check on the vehicle's current inputs.

    ``nav`` is the nav vector (:mod:`src_common.state` layout); the schedule and
    envelope checks read Mach, altitude, alpha and bank from it.
    """
    mach = float(nav[NAV_MACH])
    alt = float(nav[NAV_ALT])
    alpha = float(nav[NAV_ALPHA])
    bank = float(nav[NAV_X][PHI])
    checks = (
        check_nav_valid(nav_valid, nav, nav_age_s, cfg.nav_max_age_s),
        check_schedule_loaded(schedule, alt, mach, cfg.schedule_max_cl_real),
        check_outputs_present(outputs_present, outputs_faulted, fault_reason, output_errors),
        check_mission_valid(mission, mission_error),
        check_in_envelope(mach, alt, alpha, bank, cfg.envelope),
    )
    return PrearmReport(checks, cfg.required)


# ------------------------------------------------------------------------ config




def parse_prearm_config(data: dict[str, Any], path: str | Path = "<dict>") -> PrearmConfig:
    """Validate the ``prearm:`` section of a vehicle config mapping."""
    sec = Section(data, path).section("prearm")
    sec.only(("required", "nav_max_age_s", "schedule_max_closed_loop_real_per_s"))
    req = sec.data.get("required")
    if not isinstance(req, list) or not all(isinstance(n, str) for n in req):
        raise ConfigError(path, sec._key("required"), f"expected a list of check names from "
                          f"{CHECK_NAMES}, got {req!r}")
    for i, n in enumerate(req):
        if n not in CHECK_NAMES:
            raise ConfigError(path, sec._key(f"required[{i}]"),
                              f"unknown check {n!r}; expected one of {CHECK_NAMES}")
    # one envelope for the vehicle: the top-level `envelope:` section (the nav
    # gate's and the mission check's too)
    env = parse_envelope(data, path)
    return PrearmConfig(
        source=str(path), required=tuple(dict.fromkeys(req)),
        nav_max_age_s=sec.float("nav_max_age_s", positive=True),
        schedule_max_cl_real=sec.float("schedule_max_closed_loop_real_per_s"),
        envelope=env,
    )


def load_prearm_config(path: str | Path | None = None) -> PrearmConfig:
    """Load the ``prearm:`` section of ``config/vehicle.yaml`` (or ``path``)."""
    p = config_dir() / "vehicle.yaml" if path is None else Path(path)
    return parse_prearm_config(load_yaml(p), p)
