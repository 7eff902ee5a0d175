"""Control allocation: from demanded forces/moments (or actuator increments) to actuators.

Two allocators share one configuration (``config/control/allocation.yaml``) and
one per-tick API, ``allocate(demand, u_prev, dt) -> AllocationResult``:

:class:`PseudoInverseAllocator`
    The thesis' allocator (5.9), (5.14): ``u = u0 + pinv(B) tau``, then clipped
    to the limits. Kept as the baseline: with six demands and four controls
    (5.7) it silently trades axes in a least-squares sense and clipping throws
    away whatever the limits cut off, with no notion of which axis matters.

:class:`ConstrainedAllocator`
    Ours: a prioritised (lexicographic) box-constrained weighted least-squares
    solve. Per priority level ``k`` (highest first) it solves::

        min_u  sum_{levels j<k} mu^2 ||W_v,j (B_j (u-u0) - a_j)||^2
             +                   ||W_v,k (B_k (u-u0) - tau_k)||^2
             +               eps ||W_u (u - u_pref)||^2
        s.t.   lo <= u <= hi,
        lo = max(pos_min, u_prev - rate dt),  hi = min(pos_max, u_prev + rate dt)

    where ``a_j`` is what the earlier level achieved: the ``mu`` rows keep the
    higher-priority axes where they were (the weighting method for equality
    constraints, deviation O(1/mu^2)), so level ``k`` only uses the freedom the
    higher levels left. Each level is a small box-constrained QP solved by a
    primal active-set method (:func:`_box_qp`), warm-started from the previous
    level and the previous tick.

Demand spaces
-------------
``virtual``
    ``demand`` is ``tau`` (``m`` values, the rows of ``B``: X Y Z L M N), the
    force/moment increment about the operating point ``u0``:
    ``B (u - u0) ~ tau``. With ``u0 = 0`` this is the thesis' total demand.
``actuator``
    ``demand`` is ``du`` (``n`` values): the LQ designed on actuator inputs asks
    for ``u0 + du``. The allocator allocates its effect ``tau = B du`` under the
    limits and priorities, preferring ``u0 + du`` itself (``u_pref``), so an
    unconstrained demand comes back unchanged and a constrained one is
    redistributed consistently with the effectiveness matrix.

Guarantees: the returned ``u`` is inside ``[lo, hi]`` exactly (it is clipped
after the solve, and the solver only ever steps inside the box). A demand with
NaN or inf, a non-finite ``dt``, or a non-finite ``u_prev`` is rejected: the
last command is held (clipped to the box) and ``result.rejected`` is set.

Per tick nothing is allocated: all arrays live in the allocator and the result
object is reused (copy ``result.u`` if you keep it past the next call).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from src_common.config import ConfigError, Section, load_yaml, resolve_config
from src_common.jit import clip_into, njit
from src_common.state import ACT_NAMES

DEG = math.pi / 180.0

#: virtual-control axes in the order of the rows of the thesis' (5.13)
DEFAULT_AXES = ("X", "Y", "Z", "L", "M", "N")

# result.status values
STATUS_OK = 0  #: solved; every demanded axis met within tolerance
STATUS_UNMET = 1  #: solved; some demand could not be met (see ``unmet``)
STATUS_REJECTED = 2  #: non-finite input: last command held
STATUS_MAX_ITER = 3  #: active set did not converge in ``max_iterations`` (u still feasible)

DEMAND_SPACES = ("virtual", "actuator")


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class AllocationConfig:
    """Limits, weights and priorities of the allocator (SI: rad, rad/s, throttle 0..1).

    Attributes
    ----------
    inputs : tuple of str
        Actuator names allocated, in column order of ``B`` (subset of
        ``src_common.state.ACT_NAMES``).
    axes : tuple of str
        Virtual-control names, in row order of ``B``.
    pos_min, pos_max, rate : ndarray, shape (n,)
        Position limits and rate limit (per second) of each input.
    axis_weight : ndarray, shape (m,)
        ``W_v`` diagonal: 1 / typical magnitude of each axis (normalises N vs N m).
    input_weight : ndarray, shape (n,)
        ``W_u`` diagonal: 1 / typical range of each input.
    regularization : float
        ``eps`` (> 0): keeps the QP strictly convex and picks ``u_pref`` in the
        null space of ``B``.
    preserve_weight : float
        ``mu``: row weight that holds higher-priority axes while lower ones are
        allocated.
    priorities : tuple of tuple of int
        Axis indices per level, highest priority first. Axes in no level are
        not allocated (reported as unmet).
    demand_space : str
        ``"virtual"`` or ``"actuator"``.
    max_iterations : int
        Active-set iterations per level.
    u_pref : ndarray, shape (n,)
        Preferred command in the virtual space (default operating point).
    tolerance : float
        Relative tolerance on unmet demand for ``STATUS_OK``.
    unmet_threshold : float
        For the controller's anti-windup: demand counts as unmet on an axis
        when more than this fraction of its typical magnitude (``1 / W_v``)
        is left over.
    source : str
        File the config came from.
    """

    inputs: tuple[str, ...]
    axes: tuple[str, ...]
    pos_min: np.ndarray
    pos_max: np.ndarray
    rate: np.ndarray
    axis_weight: np.ndarray
    input_weight: np.ndarray
    regularization: float
    preserve_weight: float
    priorities: tuple[tuple[int, ...], ...]
    demand_space: str
    max_iterations: int
    u_pref: np.ndarray
    tolerance: float
    source: str = "<memory>"
    unmet_threshold: float = 0.01

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def n_axes(self) -> int:
        return len(self.axes)

    @property
    def act_index(self) -> np.ndarray:
        """Index of each allocated input in the 5-actuator vector."""
        return np.array([ACT_NAMES.index(k) for k in self.inputs], dtype=np.int64)


def _name_list(sec: Section, key: str, allowed: tuple[str, ...]) -> tuple[str, ...]:
    val = sec.data.get(key)
    full = sec._key(key)
    if val is None:
        raise ConfigError(sec.path, full, "missing")
    if not isinstance(val, list) or not val or not all(isinstance(v, str) for v in val):
        raise ConfigError(sec.path, full, f"expected a non-empty list of names, got {val!r}")
    for v in val:
        if v not in allowed:
            raise ConfigError(sec.path, full, f"unknown name {v!r}; choose from {allowed}")
    if len(set(val)) != len(val):
        raise ConfigError(sec.path, full, "names repeat")
    return tuple(val)


def _overlay(base: dict, over: dict) -> dict:
    """``base`` with ``over`` merged in, mappings recursively (lists and scalars replace)."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _overlay(out[k], v)
        else:
            out[k] = v
    return out


def load_allocation_config(name_or_path: str | Path = "allocation",
                           variant: str | None = None) -> AllocationConfig:
    """Load and validate ``config/control/<name>.yaml`` (or a path).

    ``variant`` names an entry of the file's ``variants`` mapping, merged over
    the top level (mappings key by key, lists and values replaced): the
    flap-as-secondary-pitch-effector allocation of ``ours-gust`` is one.

    Raises
    ------
    ConfigError
        Naming the file and the dotted key of the first problem.
    """
    path = resolve_config(name_or_path, "control")
    data = load_yaml(path)
    if variant is not None:
        vs = data.get("variants")
        if not isinstance(vs, dict) or not isinstance(vs.get(variant), dict):
            have = sorted(vs) if isinstance(vs, dict) else []
            raise ConfigError(path, f"variants.{variant}",
                              f"no such allocation variant (have {have})")
        data = _overlay({k: v for k, v in data.items() if k != "variants"}, vs[variant])
    root = Section(data, path)
    inputs = _name_list(root, "inputs", ACT_NAMES)
    contract = tuple(k for k in ACT_NAMES if k in inputs)
    if inputs != contract:
        key = (f"variants.{variant}.inputs" if variant is not None and "inputs" in vs[variant]
               else "inputs")
        raise ConfigError(path, key, f"inputs must follow the actuator order "
                          f"{', '.join(ACT_NAMES)}: {list(contract)}, got {list(inputs)}")
    axes = _name_list(root, "axes", DEFAULT_AXES) if root.has("axes") else DEFAULT_AXES
    n = len(inputs)

    lim = root.section("limits")
    pos_min, pos_max, rate, u_pref = (np.zeros(n) for _ in range(4))
    for i, name in enumerate(inputs):
        s = lim.section(name)
        if name == "throttle":
            # throttle is a fraction 0..1, not an angle
            pos_min[i] = s.float("min", min=0.0, max=1.0)
            pos_max[i] = s.float("max", min=0.0, max=1.0)
            rate[i] = s.float("rate_per_s", positive=True)
            u_pref[i] = s.float("preferred", 0.0, min=0.0, max=1.0)
        else:
            pos_min[i] = s.float("min_deg") * DEG
            pos_max[i] = s.float("max_deg") * DEG
            rate[i] = s.float("rate_deg_s", positive=True) * DEG
            u_pref[i] = s.float("preferred_deg", 0.0) * DEG
        if pos_min[i] > pos_max[i]:
            raise ConfigError(path, f"limits.{name}", "min is above max")
        if not pos_min[i] <= u_pref[i] <= pos_max[i]:
            raise ConfigError(path, f"limits.{name}", "preferred value is outside min..max")

    w = root.section("weights")
    ws = w.section("axis")
    axis_weight = np.array([ws.float(a, min=0.0) for a in axes])
    wi = w.section("input")
    input_weight = np.array([wi.float(k, positive=True) for k in inputs])
    eps = w.float("regularization", positive=True)
    mu = w.float("preserve", positive=True)

    raw = root.data.get("priorities")
    if not isinstance(raw, list) or not raw:
        raise ConfigError(path, "priorities", "expected a list of levels (lists of axis names)")
    seen: set[str] = set()
    levels: list[tuple[int, ...]] = []
    for k, level in enumerate(raw):
        key = f"priorities[{k}]"
        if isinstance(level, str):
            level = [level]
        if not isinstance(level, list) or not level:
            raise ConfigError(path, key, f"expected a list of axis names, got {level!r}")
        for a in level:
            if a not in axes:
                raise ConfigError(path, key, f"unknown axis {a!r}; choose from {axes}")
            if a in seen:
                raise ConfigError(path, key, f"axis {a!r} is in more than one level")
            if axis_weight[axes.index(a)] == 0.0:
                raise ConfigError(path, f"weights.axis.{a}", "a prioritised axis needs weight > 0")
            seen.add(a)
        levels.append(tuple(axes.index(a) for a in level))

    sol = root.section("solver", required=False)
    return AllocationConfig(
        inputs=inputs,
        axes=axes,
        pos_min=pos_min,
        pos_max=pos_max,
        rate=rate,
        axis_weight=axis_weight,
        input_weight=input_weight,
        regularization=eps,
        preserve_weight=mu,
        priorities=tuple(levels),
        demand_space=root.str("demand_space", "virtual", choices=DEMAND_SPACES),
        max_iterations=sol.int("max_iterations", 30, min=1),
        u_pref=u_pref,
        tolerance=sol.float("tolerance", 1e-6, positive=True),
        source=str(path),
        unmet_threshold=root.float("unmet_threshold", 0.01, positive=True),
    )


# --------------------------------------------------------------------------- result


class AllocationResult:
    """Per-tick output of an allocator; the same object (and arrays) every tick.

    Attributes
    ----------
    u : ndarray, shape (n,)
        Command, inside ``[lo, hi]`` exactly.
    achieved : ndarray, shape (m,)
        ``B (u - u0)``: what the command produces (virtual space).
    unmet : ndarray, shape (m,)
        ``tau - achieved``: demand that could not be met.
    saturated : ndarray of bool, shape (n,)
        Input held at a bound that binds (the solver would go further).
    rate_limited : ndarray of bool, shape (n,)
        Saturated at a bound set by the rate limit rather than position.
    lo, hi : ndarray, shape (n,)
        The box used this tick.
    tau : ndarray, shape (m,)
        The virtual demand actually allocated (``B du`` in actuator space).
    iterations : int
        Active-set iterations, summed over priority levels.
    rejected : bool
        Demand was non-finite: last command held.
    status : int
        One of the ``STATUS_*`` constants.
    """

    __slots__ = ("u", "achieved", "unmet", "saturated", "rate_limited", "lo", "hi", "tau",
                 "iterations", "rejected", "status")

    def __init__(self, n: int, m: int):
        self.u = np.zeros(n)
        self.achieved = np.zeros(m)
        self.unmet = np.zeros(m)
        self.saturated = np.zeros(n, dtype=np.bool_)
        self.rate_limited = np.zeros(n, dtype=np.bool_)
        self.lo = np.zeros(n)
        self.hi = np.zeros(n)
        self.tau = np.zeros(m)
        self.iterations = 0
        self.rejected = False
        self.status = STATUS_OK


# --------------------------------------------------------------------------- kernels


@njit
def _all_finite(x: np.ndarray) -> bool:
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit
def _all_finite_2d(x: np.ndarray) -> bool:
    for i in range(x.shape[0]):
        for j in range(x.shape[1]):
            if not math.isfinite(x[i, j]):
                return False
    return True


@njit
def _abs_max(x: np.ndarray) -> float:
    """``max(abs(x))`` without temporaries (exact: no rounding involved)."""
    m = abs(x[0])
    for i in range(1, x.shape[0]):
        a = abs(x[i])
        if a > m or a != a:  # NaN propagates as np.max does
            m = a
            if a != a:
                return a
    return m


@njit
def _bind_flags(bind, from_rate, saturated, rate_limited):
    """Saturated / rate-limited masks from the binding bounds of the WLS solve."""
    for i in range(bind.shape[0]):
        b = bind[i]
        saturated[i] = b != 0
        rate_limited[i] = b != 0 and (from_rate[i] & (1 if b < 0 else 2)) != 0


@njit
def _box(u_prev, dt, pos_min, pos_max, rate, lo, hi, from_rate):
    """Combined position and rate box over one tick; ``from_rate`` marks rate-set bounds."""
    for i in range(lo.shape[0]):
        a = u_prev[i] - rate[i] * dt
        b = u_prev[i] + rate[i] * dt
        lo[i] = pos_min[i]
        hi[i] = pos_max[i]
        from_rate[i] = 0
        if a > lo[i]:
            lo[i] = a
            from_rate[i] |= 1
        if b < hi[i]:
            hi[i] = b
            from_rate[i] |= 2
        if lo[i] > hi[i]:
            # u_prev outside the position limits by more than a tick's travel:
            # the nearest reachable point is the violated limit itself, which
            # is also the only legal one; never go beyond a position limit.
            if u_prev[i] > pos_max[i]:
                lo[i] = pos_max[i]
                hi[i] = pos_max[i]
            else:
                lo[i] = pos_min[i]
                hi[i] = pos_min[i]
            from_rate[i] = 0


@njit
def _pin_box(pinned, pin_position, u_prev, lo, hi, from_rate):
    """Collapse the box of each pinned input onto its pin position."""
    for i in range(lo.shape[0]):
        if pinned[i]:
            lo[i] = pin_position[i]
            hi[i] = pin_position[i]
            u_prev[i] = pin_position[i]
            from_rate[i] = 0


@njit
def _box_qp(H, f, lo, hi, x, state, Hr, rhs, idx, max_iter, tol):
    """Minimise ``0.5 x'Hx - f'x`` over ``lo <= x <= hi`` (primal active set).

    ``H`` must be symmetric positive definite. ``x`` (in/out) is the warm start,
    ``state`` (in/out) the working set: -1 at lower, +1 at upper, 0 free. The
    iterate stays feasible throughout, so stopping early still gives a
    feasible point. Returns the iteration count, negative if ``max_iter`` ran
    out.
    """
    n = x.shape[0]
    for i in range(n):  # make the warm start consistent and feasible
        if lo[i] >= hi[i]:
            state[i] = -1
        if state[i] == -1:
            x[i] = lo[i]
        elif state[i] == 1:
            x[i] = hi[i]
        elif x[i] < lo[i]:
            x[i] = lo[i]
        elif x[i] > hi[i]:
            x[i] = hi[i]
    for it in range(max_iter):
        nf = 0
        for i in range(n):
            if state[i] == 0:
                idx[nf] = i
                nf += 1
        if nf > 0:
            # reduced system H_FF x_F = f_F - H_FA x_A, by Cholesky in place
            for a in range(nf):
                i = idx[a]
                s = f[i]
                for j in range(n):
                    if state[j] != 0:
                        s -= H[i, j] * x[j]
                rhs[a] = s
                for b in range(nf):
                    Hr[a, b] = H[i, idx[b]]
            for a in range(nf):
                s = Hr[a, a]
                for c in range(a):
                    s -= Hr[a, c] * Hr[a, c]
                if s <= 0.0:
                    s = 1e-300  # cannot happen for H > 0; guard against round-off
                d = math.sqrt(s)
                Hr[a, a] = d
                for b in range(a + 1, nf):
                    s = Hr[b, a]
                    for c in range(a):
                        s -= Hr[b, c] * Hr[a, c]
                    Hr[b, a] = s / d
            for a in range(nf):  # forward substitution
                s = rhs[a]
                for c in range(a):
                    s -= Hr[a, c] * rhs[c]
                rhs[a] = s / Hr[a, a]
            for a in range(nf - 1, -1, -1):  # back substitution
                s = rhs[a]
                for c in range(a + 1, nf):
                    s -= Hr[c, a] * rhs[c]
                rhs[a] = s / Hr[a, a]
            # longest feasible step towards the working-set optimum
            alpha = 1.0
            block = -1
            side = 0
            for a in range(nf):
                i = idx[a]
                p = rhs[a] - x[i]
                if p < 0.0 and rhs[a] < lo[i]:
                    t = (lo[i] - x[i]) / p
                    if t < alpha:
                        alpha, block, side = t, i, -1
                elif p > 0.0 and rhs[a] > hi[i]:
                    t = (hi[i] - x[i]) / p
                    if t < alpha:
                        alpha, block, side = t, i, 1
            if alpha < 0.0:
                alpha = 0.0
            for a in range(nf):
                i = idx[a]
                v = x[i] + alpha * (rhs[a] - x[i])
                x[i] = min(max(v, lo[i]), hi[i])
            if block >= 0:
                state[block] = side
                x[block] = lo[block] if side < 0 else hi[block]
                continue
        # optimal on the working set: drop the bound with the most negative multiplier
        worst = -1
        wval = 0.0
        for i in range(n):
            if state[i] == 0 or lo[i] >= hi[i]:
                continue
            g = -f[i]
            for j in range(n):
                g += H[i, j] * x[j]
            lam = g if state[i] < 0 else -g
            thr = -tol * (abs(f[i]) + H[i, i] * (abs(x[i]) + 1.0))
            if lam < thr and lam < wval:
                worst = i
                wval = lam
        if worst < 0:
            return it + 1
        state[worst] = 0
    return -max_iter


@njit
def _allocate_wls(B, Bu0, target, Wv, row_level, n_levels, Wu2, u_pref, eps, mu,
                  lo, hi, lo_w, hi_w, x, state, H, f, Hr, rhs, idx, max_iter, tol, ach,
                  bind):
    """Lexicographic levels of box-constrained WLS; returns total iterations (<0: ran out).

    ``bind`` (out) gets -1 / +1 for inputs whose lower / upper bound binds at
    some level, 0 otherwise.
    """
    m, n = B.shape
    for i in range(n):
        bind[i] = 0
        lo_w[i] = lo[i]
        hi_w[i] = hi[i]
    total = 0
    ran_out = False
    for k in range(n_levels):
        # H = B' W B + eps Wu^2 ; f = B' W t + eps Wu^2 u_pref  (W per row, by level)
        for i in range(n):
            for j in range(n):
                H[i, j] = 0.0
            H[i, i] = eps * Wu2[i]
            f[i] = eps * Wu2[i] * u_pref[i]
        for r in range(m):
            lv = row_level[r]
            if lv < 0 or lv > k:
                continue
            w = Wv[r] * Wv[r]
            if lv < k:
                w *= mu * mu
                t = ach[r] + Bu0[r]  # hold what the higher level achieved
            else:
                t = target[r] + Bu0[r]
            for i in range(n):
                bi = B[r, i] * w
                f[i] += bi * t
                for j in range(n):
                    H[i, j] += bi * B[r, j]
        it = _box_qp(H, f, lo_w, hi_w, x, state, Hr, rhs, idx, max_iter, tol)
        if it < 0:
            ran_out = True
            it = -it
        total += it
        # Bounds that bind at this level stay put for the lower levels. For a
        # least-squares level every minimiser has the same B_k u and so the same
        # gradient and multipliers: a bound with a positive multiplier holds at
        # all of them, and freezing it is exact (and stops the lower levels from
        # nibbling at a saturated higher-priority axis through the mu rows).
        # The regularisation is left out of the test: it must not freeze an
        # input that merely rests at a bound nearest u_pref.
        for i in range(n):
            g = -f[i] + eps * Wu2[i] * (x[i] - u_pref[i])
            for j in range(n):
                g += H[i, j] * x[j]
            hd = H[i, i] - eps * Wu2[i]
            # the regularisation leaves O(eps) data gradients at a regularised
            # optimum; only a multiplier well above that scale means "binding"
            gtol = (1e3 * eps * Wu2[i] * (hi[i] - lo[i] + abs(x[i] - u_pref[i]) + 1.0)
                    + 1e-9 * (abs(f[i]) + hd * (abs(x[i]) + 1.0)))
            if lo_w[i] >= hi_w[i]:
                if bind[i] == 0 and lo[i] >= hi[i]:  # box collapsed (dt = 0)
                    if g > gtol:
                        bind[i] = -1  # wants to go lower
                    elif g < -gtol:
                        bind[i] = 1
            elif state[i] != 0 and -g * state[i] > gtol:
                bind[i] = state[i]
                lo_w[i] = x[i]
                hi_w[i] = x[i]
        for r in range(m):  # achieved, relative to the operating point
            s = -Bu0[r]
            for j in range(n):
                s += B[r, j] * x[j]
            ach[r] = s
    return -total if ran_out else total


# --------------------------------------------------------------------------- allocators


class _AllocatorBase:
    """Shared state: effectiveness, operating point, limits, result buffers."""

    def __init__(self, B: np.ndarray, config: AllocationConfig | None = None,
                 demand_space: str | None = None):
        cfg = config if config is not None else load_allocation_config()
        B = np.asarray(B, dtype=float)
        if B.shape != (cfg.n_axes, cfg.n_inputs):
            raise ValueError(
                f"B must be {cfg.n_axes}x{cfg.n_inputs} (axes {cfg.axes} x inputs "
                f"{cfg.inputs}), got {B.shape}")
        space = demand_space if demand_space is not None else cfg.demand_space
        if space not in DEMAND_SPACES:
            raise ValueError(f"demand_space must be one of {DEMAND_SPACES}, got {space!r}")
        self.config = cfg
        self.demand_space = space
        n, m = cfg.n_inputs, cfg.n_axes
        self.n, self.m = n, m
        self.B = np.zeros((m, n))
        self.u0 = cfg.u_pref.copy()  # operating point (trim); default the preferred command
        self._Bu0 = np.zeros(m)
        self._bu0_stale = False  # B or u0 changed since _Bu0 = B u0 was formed
        self._u_last = np.clip(cfg.u_pref, cfg.pos_min, cfg.pos_max)
        self._tau = np.zeros(m)
        self._from_rate = np.zeros(n, dtype=np.int64)
        self._uprev = np.zeros(n)
        # inputs pinned at a position (a stuck surface): box lo = hi there
        self.pinned = np.zeros(n, dtype=np.bool_)
        self.pin_position = np.zeros(n)
        self._n_pinned = 0
        self.result = AllocationResult(n, m)
        if not self.set_effectiveness(B):
            raise ValueError("B must be finite")

    def pin(self, i: int, position: float | None) -> None:
        """Pin input ``i`` (column of ``B``) at ``position``, or free it (``None``).

        A pinned input's box is ``lo = hi = position`` every tick (its position
        and rate limits do not apply: it is where it is), so the solve
        re-allocates the demand over the other inputs and counts the pinned
        one's effect ``B_i (position - u0_i)`` as a known input in
        ``achieved``. It is never reported saturated or rate-limited.
        Between ticks.

        Raises
        ------
        ValueError
            For an index outside ``0..n-1`` or a non-finite position.
        """
        if not 0 <= int(i) < self.n:
            raise ValueError(f"input index {i} outside 0..{self.n - 1} ({self.config.inputs})")
        i = int(i)
        if position is None:
            self.pinned[i] = False
        else:
            if not math.isfinite(position):
                raise ValueError(f"pin position of {self.config.inputs[i]} must be finite, "
                                 f"got {position!r}")
            self.pinned[i] = True
            self.pin_position[i] = float(position)
            self._u_last[i] = float(position)
        self._n_pinned = int(np.count_nonzero(self.pinned))

    # -- per-tick setters (no allocation)

    def set_effectiveness(self, B: np.ndarray) -> bool:
        """Replace ``B`` (e.g. from the gain schedule); a non-finite B is refused (False)."""
        if B.shape != self.B.shape or not _all_finite_2d(B):
            return False
        self.B[:] = B
        self._bu0_stale = True  # B u0 formed when next needed (u0 is often set next)
        self._effectiveness_changed()
        return True

    def set_operating_point(self, u0: np.ndarray) -> bool:
        """Set the linearisation point (trim command) demands are relative to."""
        if u0.shape != self.u0.shape or not _all_finite(u0):
            return False
        self.u0[:] = u0
        self._bu0_stale = True
        return True

    def _bu0(self) -> np.ndarray:
        """``B u0`` of the current B and u0 (formed once after either changed)."""
        if self._bu0_stale:
            np.dot(self.B, self.u0, out=self._Bu0)
            self._bu0_stale = False
        return self._Bu0

    def _effectiveness_changed(self) -> None:
        pass

    # -- helpers

    def _prepare(self, demand: np.ndarray, u_prev: np.ndarray, dt: float,
                 space: str | None = None) -> bool:
        """Box and virtual demand; False if the input is non-finite (then hold)."""
        cfg, res = self.config, self.result
        up = self._uprev
        if u_prev.shape == up.shape and _all_finite(u_prev):
            up[:] = u_prev
        else:
            up[:] = self._u_last
        ok = math.isfinite(dt) and dt >= 0.0
        _box(up, dt if ok else 0.0, cfg.pos_min, cfg.pos_max, cfg.rate,
             res.lo, res.hi, self._from_rate)
        if self._n_pinned:
            _pin_box(self.pinned, self.pin_position, up, res.lo, res.hi, self._from_rate)
        space = self.demand_space if space is None else space
        expected = self.m if space == "virtual" else self.n
        if not ok or demand.shape != (expected,) or not _all_finite(demand):
            return False
        if space == "virtual":
            self._tau[:] = demand
        else:
            np.dot(self.B, demand, out=self._tau)
        return True

    def _hold(self) -> AllocationResult:
        res = self.result
        clip_into(self._uprev, res.lo, res.hi, res.u)
        res.tau[:] = 0.0
        self._finish(rejected=True)
        return res

    def _finish(self, rejected: bool = False) -> None:
        res = self.result
        clip_into(res.u, res.lo, res.hi, res.u)  # exact containment, whatever happened
        np.dot(self.B, res.u, out=res.achieved)
        res.achieved -= self._bu0()
        if rejected:
            res.unmet[:] = 0.0
            res.saturated[:] = False
            res.rate_limited[:] = False
            res.rejected = True
            res.status = STATUS_REJECTED
            res.iterations = 0
        else:
            res.tau[:] = self._tau
            np.subtract(self._tau, res.achieved, out=res.unmet)
            res.rejected = False
        self._u_last[:] = res.u


class PseudoInverseAllocator(_AllocatorBase):
    """The thesis' allocator (5.9)/(5.14): ``u = u0 + pinv(B) tau``, clipped to the box.

    Parameters
    ----------
    B : ndarray, shape (m, n)
        Control effectiveness (virtual axes x inputs), e.g. (5.13) in SI.
    config : AllocationConfig, optional
        Limits (default: ``config/control/allocation.yaml``).
    demand_space : str, optional
        ``"virtual"`` (the thesis) or ``"actuator"`` (then ``u = u0 + du`` clipped).
    """

    def __init__(self, B: np.ndarray, config: AllocationConfig | None = None,
                 demand_space: str | None = None):
        self.B_pinv = np.zeros((np.shape(B)[1], np.shape(B)[0]))
        super().__init__(B, config, demand_space)

    def _effectiveness_changed(self) -> None:
        # SVD allocates, but only when the schedule hands a new B, not per tick
        self.B_pinv[:] = np.linalg.pinv(self.B)

    def allocate(self, demand: np.ndarray, u_prev: np.ndarray, dt: float) -> AllocationResult:
        """Allocate one tick. See the module docstring for spaces and guarantees."""
        res = self.result
        if not self._prepare(demand, u_prev, dt):
            return self._hold()
        if self.demand_space == "virtual":
            np.dot(self.B_pinv, self._tau, out=res.u)
        else:
            res.u[:] = demand
        res.u += self.u0
        # what clipping cuts off, before it does (for the saturated masks)
        for i in range(self.n):
            below = res.u[i] < res.lo[i]
            sat = below or res.u[i] > res.hi[i]
            res.saturated[i] = sat
            res.rate_limited[i] = sat and bool(self._from_rate[i] & (1 if below else 2))
        self._finish()
        res.iterations = 0
        tol = self.config.tolerance * (1.0 + _abs_max(self._tau))
        res.status = STATUS_UNMET if _abs_max(res.unmet) > tol else STATUS_OK
        return res


class ConstrainedAllocator(_AllocatorBase):
    """Prioritised box-constrained weighted least-squares allocator.

    Parameters
    ----------
    B : ndarray, shape (m, n)
        Control effectiveness (virtual axes x inputs), SI (per rad, per unit throttle).
    config : AllocationConfig, optional
        Limits, weights, priorities (default: ``config/control/allocation.yaml``).
    demand_space : str, optional
        Overrides ``config.demand_space``.

    Notes
    -----
    ``allocate`` solves one QP per priority level; the objective and the
    lexicographic scheme are in the module docstring.
    """

    def __init__(self, B: np.ndarray, config: AllocationConfig | None = None,
                 demand_space: str | None = None):
        super().__init__(B, config, demand_space)
        cfg = self.config
        n, m = self.n, self.m
        self._row_level = np.full(m, -1, dtype=np.int64)
        for k, level in enumerate(cfg.priorities):
            for a in level:
                self._row_level[a] = k
        self._n_levels = len(cfg.priorities)
        self._Wu2 = cfg.input_weight**2
        self._u_pref = cfg.u_pref.copy()
        self._x = self._u_last.copy()
        self._state = np.zeros(n, dtype=np.int64)
        self._H = np.zeros((n, n))
        self._f = np.zeros(n)
        self._Hr = np.zeros((n, n))
        self._rhs = np.zeros(n)
        self._idx = np.zeros(n, dtype=np.int64)
        self._ach = np.zeros(m)
        self._pref_du = np.zeros(n)
        self._bind = np.zeros(n, dtype=np.int64)
        self._lo_w = np.zeros(n)
        self._hi_w = np.zeros(n)

    def set_preferred(self, u_pref: np.ndarray) -> bool:
        """Preferred command in the virtual space (default: the config's ``preferred``)."""
        if u_pref.shape != self._u_pref.shape or not np.isfinite(u_pref).all():
            return False
        self._u_pref[:] = u_pref
        return True

    def allocate(self, demand: np.ndarray, u_prev: np.ndarray, dt: float) -> AllocationResult:
        """Allocate one tick.

        Parameters
        ----------
        demand : ndarray
            ``tau`` (m,) in the virtual space or ``du`` (n,) in the actuator space.
        u_prev : ndarray, shape (n,)
            Last command (the rate box is centred on it).
        dt : float
            Tick length, s.

        Returns
        -------
        AllocationResult
            The allocator's reused result object.
        """
        if not self._prepare(demand, u_prev, dt):
            return self._hold()
        if self.demand_space == "actuator":
            np.add(self.u0, demand, out=self._pref_du)  # prefer the LQ's own command
            pref = self._pref_du
        else:
            pref = self._u_pref
        return self._solve(pref)

    def allocate_effect(self, tau: np.ndarray, pref: np.ndarray, u_prev: np.ndarray,
                        dt: float) -> AllocationResult:
        """Allocate the effect ``tau`` (m,) about ``u0``, preferring the command ``pref`` (n,).

        The actuator-space solve with its two ingredients given separately:
        for an effector linearised about its last command rather than about
        the position it should return to (the flap as a secondary pitch
        effector, ``flightsw.control.lq_alloc``), ``u0`` and ``pref`` differ.
        Non-finite input holds the last command, as :meth:`allocate`.
        """
        if (not self._prepare(tau, u_prev, dt, "virtual") or pref.shape != (self.n,)
                or not _all_finite(pref)):
            return self._hold()
        return self._solve(pref)

    def _solve(self, pref: np.ndarray) -> AllocationResult:
        cfg, res = self.config, self.result
        self._x[:] = self._uprev  # warm start: the last command, working set from last tick
        it = _allocate_wls(self.B, self._bu0(), self._tau, cfg.axis_weight, self._row_level,
                           self._n_levels, self._Wu2, pref, cfg.regularization,
                           cfg.preserve_weight, res.lo, res.hi, self._lo_w, self._hi_w,
                           self._x, self._state,
                           self._H, self._f, self._Hr, self._rhs, self._idx,
                           cfg.max_iterations, 1e-12, self._ach, self._bind)
        res.u[:] = self._x
        self._finish()
        res.iterations = abs(it)
        _bind_flags(self._bind, self._from_rate, res.saturated, res.rate_limited)
        if self._n_pinned:
            for i in range(self.n):
                if self.pinned[i]:
                    res.saturated[i] = False
                    res.rate_limited[i] = False
        if it < 0:
            res.status = STATUS_MAX_ITER
        else:
            tol = cfg.tolerance * (1.0 + _abs_max(self._tau))
            res.status = STATUS_UNMET if _abs_max(res.unmet) > tol else STATUS_OK
        return res
