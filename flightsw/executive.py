"""Fixed-rate flight executive: rate groups on one base tick.

The executive owns the loop; tasks are plain callables ``fn(t_s) -> None``
registered by name against ``config/executive.yaml``. Each base tick ``k``
has the absolute deadline ``t0 + k / base_rate`` (never an accumulated sum,
so there is no drift). A tick that starts a whole period or more late is a
cycle slip: the missed ticks are counted and dropped and the loop re-anchors
on the same grid; it never runs a burst of catch-up ticks.

Order within a tick:

1. wait for the deadline (``hal.sleep_until``), detect resets and slips,
   record the jitter;
2. the control chain (the group with ``chain: true``), its tasks in their
   configured ``order`` (nav input, guidance, controller, allocator,
   actuator output);
3. the other groups that are due: ``inline`` groups run here, after the
   chain, so they can only ever use the rest of this tick; ``thread``
   groups are handed to their worker thread and their results are picked
   up by whoever reads them on a later tick. A worker still busy when its
   group is due again makes the group skip that period (counted), so a
   hung or slow low-rate task cannot delay the chain or pile up work;
4. the health check at its own rate.

Why two modes: Python cannot pre-empt a running function, so the only way
to guarantee that a slow task never delays the next chain tick on a real
clock is to run it on another thread. In lockstep (simulated time) a slow
task delays nothing in simulated time, and running inline keeps the run
deterministic; ``mode: auto`` picks inline for lockstep HALs and thread
otherwise. Outside lockstep an inline task that would not fit in what is
left of the tick is deferred to a later tick (ArduPilot-style admission).

Faults: an exception in a task is caught, counted, reported as an event, and
the task is isolated (``on_error: isolate``) or restarted after a delay
through its reset hook (``on_error: restart``). A fault on the chain puts the
HAL in failsafe at once; the chain's remaining tasks are skipped while any
chain task is isolated, and the HAL stays latched until re-armed.

Time comes only from the HAL: ``hal.time_s``/``hal.sleep_until`` for the
schedule and ``hal.perf_counter`` for execution times.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from flightsw.hal.base import Hal
from src_common.config import ConfigError, Section, config_dir, load_yaml

TaskFn = Callable[[float], None]

# Task states.
UNBOUND, OK, ISOLATED, RESTARTING = "unbound", "ok", "isolated", "restarting"
#: an ``optional`` task nothing bound when the executive started: not run, not reported
DISABLED = "disabled"


# --------------------------------------------------------------------------- config


@dataclass(frozen=True)
class GroupSpec:
    name: str
    rate_hz: float
    divisor: int  # runs every `divisor` base ticks
    offset: int  # phase, in base ticks, to spread low-rate load
    chain: bool
    mode: str  # "inline", "thread" or "auto" (non-chain groups)


@dataclass(frozen=True)
class TaskSpec:
    name: str
    group: str
    order: int
    budget_s: float
    on_error: str  # "isolate" or "restart"
    max_restarts: int
    restart_delay_s: float
    overrun_limit: int  # consecutive overruns that isolate the task; 0: never
    optional: bool = False  # may stay unbound (a launcher binds it or not): then disabled


@dataclass(frozen=True)
class ExecutiveConfig:
    source: str
    base_rate_hz: float
    groups: tuple[GroupSpec, ...]
    tasks: tuple[TaskSpec, ...]
    jitter_bin_s: float
    jitter_bins: int
    exec_min_s: float
    exec_max_s: float
    exec_bins: int
    health_rate_hz: float
    stale_periods: int
    admission: bool
    tick_fraction: float
    max_events: int
    #: outside lockstep, the interpreter's thread switch interval during a run
    #: (None: left as it is); see ``config/executive.yaml``
    switch_interval_s: float | None = None

    @property
    def period_s(self) -> float:
        return 1.0 / self.base_rate_hz


def _divisor(base: float, rate: float, path: Any, key: str) -> int:
    div = base / rate
    n = int(round(div))
    if n < 1 or abs(div - n) > 1e-9 * div:
        raise ConfigError(path, key, f"{rate} Hz does not divide the base rate {base} Hz")
    return n


def parse_executive_config(data: dict[str, Any], path: str | Path = "<dict>") -> ExecutiveConfig:
    """Validate an executive config mapping (the content of ``executive.yaml``)."""
    root = Section(data, path)
    base = root.float("base_rate_hz", positive=True)
    gsec = root.section("groups")
    if not gsec.data:
        raise ConfigError(path, "groups", "no groups")
    groups = []
    for name in gsec.data:
        g = gsec.section(name)
        rate = g.float("rate_hz", positive=True)
        div = _divisor(base, rate, path, f"groups.{name}.rate_hz")
        offset = g.int("offset", 0, min=0)
        if offset >= div:
            raise ConfigError(path, f"groups.{name}.offset", f"must be < {div}")
        groups.append(GroupSpec(name, rate, div, offset, g.bool("chain", False),
                                g.str("mode", "auto", choices=("inline", "thread", "auto"))))
    chains = [g for g in groups if g.chain]
    if len(chains) != 1:
        raise ConfigError(path, "groups", f"exactly one group needs chain: true, got {len(chains)}")
    names = {g.name for g in groups}
    tsec = root.section("tasks")
    tasks = []
    orders: dict[tuple[str, int], str] = {}
    for name in tsec.data:
        t = tsec.section(name)
        group = t.str("group")
        if group not in names:
            raise ConfigError(path, f"tasks.{name}.group", f"no group {group!r}")
        order = t.int("order", 0, min=0)
        if (group, order) in orders:
            raise ConfigError(path, f"tasks.{name}.order",
                              f"same order {order} as {orders[(group, order)]!r}")
        orders[(group, order)] = name
        tasks.append(TaskSpec(
            name=name, group=group, order=order,
            budget_s=t.float("budget_us", positive=True) * 1e-6,
            on_error=t.str("on_error", "isolate", choices=("isolate", "restart")),
            max_restarts=t.int("max_restarts", 3, min=0),
            restart_delay_s=t.float("restart_delay_s", 1.0, min=0.0),
            overrun_limit=t.int("overrun_limit", 0, min=0),
            optional=t.bool("optional", False),
        ))
    if not any(t.group == chains[0].name for t in tasks):
        raise ConfigError(path, "tasks", "the chain group has no tasks")
    jit = root.section("jitter")
    ex = root.section("exec_hist")
    hl = root.section("health")
    adm = root.section("inline_admission", required=False)
    exec_min = ex.float("min_us", positive=True) * 1e-6
    exec_max = ex.float("max_us", positive=True) * 1e-6
    if exec_max <= exec_min:
        raise ConfigError(path, "exec_hist.max_us", "must be > min_us")
    health_rate = hl.float("rate_hz", positive=True)
    _divisor(base, health_rate, path, "health.rate_hz")
    return ExecutiveConfig(
        source=str(path), base_rate_hz=base, groups=tuple(groups), tasks=tuple(tasks),
        jitter_bin_s=jit.float("bin_us", positive=True) * 1e-6,
        jitter_bins=jit.int("bins", min=2),
        exec_min_s=exec_min, exec_max_s=exec_max, exec_bins=ex.int("bins", min=2),
        health_rate_hz=health_rate, stale_periods=hl.int("stale_periods", min=1),
        admission=adm.bool("enabled", True),
        tick_fraction=adm.float("tick_fraction", 0.8, min=0.0, max=1.0),
        max_events=root.int("max_events", 200, min=1),
        switch_interval_s=(None if root.data.get("gil_switch_interval_us") is None else
                           root.float("gil_switch_interval_us", min=50.0, max=5000.0) * 1e-6),
    )


def load_executive_config(name_or_path: str | Path = "executive") -> ExecutiveConfig:
    """Load ``config/executive.yaml`` (or a path); errors are ``ConfigError``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml"):
        path = p
    else:
        path = config_dir() / f"{p}.yaml"  # top-level config, not a kind/ folder
        if not path.exists():
            raise ConfigError(name_or_path, "<file>", f"no such config {path}")
    return parse_executive_config(load_yaml(path), path)


# --------------------------------------------------------------------------- runtime


class _Hist:
    """Fixed-bin histogram, preallocated; bin edges chosen once."""

    def __init__(self, edges: np.ndarray):
        self.edges = edges  # upper edges; the last bin is overflow
        # a list of ints: an increment per task run is a list store, not a numpy item
        self.counts = [0] * edges.shape[0]
        self.n = 0
        self.sum = 0.0
        self.max = 0.0

    def quantile(self, q: float) -> float:
        """Upper edge of the bin holding quantile ``q`` (capped at the max seen)."""
        if self.n == 0:
            return 0.0
        i = int(np.searchsorted(np.cumsum(self.counts), math.ceil(q * self.n)))
        return min(float(self.edges[min(i, self.edges.shape[0] - 1)]), self.max)


class _LinHist(_Hist):
    def __init__(self, bin_w: float, nbins: int):
        edges = bin_w * np.arange(1, nbins + 1, dtype=float)
        edges[-1] = math.inf
        super().__init__(edges)
        self.inv_w = 1.0 / bin_w
        self.last = nbins - 1

    def add(self, v: float) -> None:
        i = int(v * self.inv_w)
        self.counts[i if i < self.last else self.last] += 1
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v


class _LogHist(_Hist):
    def __init__(self, lo: float, hi: float, nbins: int):
        # Bin 0 is [0, lo); bins 1..n-2 geometric up to hi; the last is overflow.
        edges = np.empty(nbins)
        edges[0] = lo
        edges[1:-1] = np.geomspace(lo, hi, nbins - 1)[1:]
        edges[-1] = math.inf
        super().__init__(edges)
        self.lo = lo
        self.inv_log_ratio = (nbins - 2) / math.log(hi / lo)
        self.last = nbins - 1

    def add(self, v: float) -> None:
        if v < self.lo:
            i = 0
        else:
            i = 1 + int(math.log(v / self.lo) * self.inv_log_ratio)
            if i > self.last:
                i = self.last
        self.counts[i] += 1
        self.n += 1
        self.sum += v
        if v > self.max:
            self.max = v


class Task:
    """Runtime record of one task (statistics, state, policy)."""

    def __init__(self, spec: TaskSpec, group: GroupSpec, cfg: ExecutiveConfig):
        self.spec = spec
        self.name = spec.name
        self.group = group
        self.fn: TaskFn | None = None
        self.reset: Callable[[], None] | None = None
        self.state = UNBOUND
        self.hist = _LogHist(cfg.exec_min_s, cfg.exec_max_s, cfg.exec_bins)
        self.errors = 0
        self.overruns = 0
        self.consecutive_overruns = 0
        self.restarts = 0
        self.restart_at_t = math.inf
        self.skips = 0  # due while its worker was still busy
        self.deferrals = 0  # inline admission pushed it to a later tick
        self.last_ok_tick = -1  # check-in: tick of the last completed run
        self.last_error: BaseException | None = None
        self.running = False
        self.pending = False  # inline: due but not yet run (deferred)
        self.last_s = 0.0  # execution time of the last run


class _Worker:
    """One thread per ``thread`` group: runs the group's tasks when posted."""

    def __init__(self, exe: Executive, group: GroupSpec, tasks: list[Task]):
        self.exe = exe
        self.group = group
        self.tasks = tasks
        self.busy = False
        self.t = 0.0
        self.tick = 0
        self._go = threading.Event()
        self._stop = False
        self.thread = threading.Thread(target=self._loop, name=f"exec-{group.name}",
                                       daemon=True)
        self.thread.start()

    def post(self, t: float, tick: int) -> bool:
        if self.busy:
            return False
        self.busy = True
        self.t = t
        self.tick = tick
        self._go.set()
        return True

    def _loop(self) -> None:
        while True:
            self._go.wait()
            self._go.clear()
            if self._stop:
                return
            for task in self.tasks:
                if task.state == OK:
                    self.exe._run_task(task, self.t, self.tick, False)
            self.busy = False

    def stop(self) -> None:
        self._stop = True
        self._go.set()


class Executive:
    """The fixed-rate loop.

    Parameters
    ----------
    hal
        Time, nav, outputs; the only clock the executive uses.
    config
        ``load_executive_config()`` by default.
    on_event
        Called with each event dict (errors, isolations, restarts, health
        changes, resets) as it happens; events also go to :attr:`events`.

    Examples
    --------
    >>> exe = Executive(hal)                       # doctest: +SKIP
    >>> exe.bind("nav_input", lambda t: ...)       # doctest: +SKIP
    >>> exe.run(duration_s=10.0, stats_json="stats.json")  # doctest: +SKIP
    """

    def __init__(self, hal: Hal, config: ExecutiveConfig | None = None,
                 on_event: Callable[[dict[str, Any]], None] | None = None):
        self.hal = hal
        self.cfg = cfg = config if config is not None else load_executive_config()
        self.period = cfg.period_s
        self.on_event = on_event
        self.groups = {g.name: g for g in cfg.groups}
        self.chain_group = next(g for g in cfg.groups if g.chain)
        self.tasks: dict[str, Task] = {}
        for spec in sorted(cfg.tasks, key=lambda s: (s.group, s.order)):
            self.tasks[spec.name] = Task(spec, self.groups[spec.group], cfg)
        self.chain = [t for t in self.tasks.values() if t.group.chain]
        self._others: list[tuple[GroupSpec, list[Task]]] = []
        for g in sorted(cfg.groups, key=lambda g: -g.rate_hz):
            if not g.chain:
                self._others.append((g, [t for t in self.tasks.values() if t.group is g]))
        self._next_due = {g.name: g.offset for g in cfg.groups}
        self._workers: dict[str, _Worker] = {}
        self._group_skips = {g.name: 0 for g in cfg.groups}
        self.jitter = _LinHist(cfg.jitter_bin_s, cfg.jitter_bins)
        # The whole chain per tick it completed: the sum of its tasks' times
        # (no extra clock readings), same bins as a task.
        self.chain_hist = _LogHist(cfg.exec_min_s, cfg.exec_max_s, cfg.exec_bins)
        self.events: deque[dict[str, Any]] = deque(maxlen=cfg.max_events)
        self.event_count = 0  # events since start (the deque keeps the last max_events)
        self.overruns = 0  # task runs over their budget since start, all tasks
        self._health_div = int(round(cfg.base_rate_hz / cfg.health_rate_hz))
        self._health_state: dict[str, str] = {}
        self._seen_health: set[str] = set()
        # Schedule state.
        self.t0 = 0.0
        self.k = 0  # grid index of the next tick
        self.ticks = 0  # ticks executed
        self.slips = 0  # base periods missed (dropped)
        self.resets = 0
        self.chain_faults = 0
        self.chain_ok = True
        self._reset_seen = hal.reset_count
        self._started = False
        self._saved_switch: float | None = None  # the switch interval before start()
        self._stop = False
        self._tick_perf0 = 0.0
        self._perf_start = 0.0
        self._perf_end: float | None = None
        self._t_start = 0.0
        self._t_flown = 0.0

    # ------------------------------------------------------------ registration
    def bind(self, name: str, fn: TaskFn, reset: Callable[[], None] | None = None) -> None:
        """Attach the callable of a configured task (``fn(t_s)``; ``reset()``
        is called on a restart and on a simulator reset)."""
        if name not in self.tasks:
            raise KeyError(f"task {name!r} is not in {self.cfg.source} (tasks: "
                           f"{', '.join(self.tasks)})")
        task = self.tasks[name]
        task.fn = fn
        task.reset = reset
        task.state = OK

    def checkin(self, name: str) -> None:
        """Explicit health ping from inside a long-running task."""
        self.tasks[name].last_ok_tick = self.ticks

    # ----------------------------------------------------------------- running
    def start(self) -> None:
        """Anchor the schedule on the HAL's current time; start worker threads."""
        hal = self.hal
        lockstep = bool(hal.lockstep)
        for g, tasks in self._others:
            mode = g.mode if g.mode != "auto" else ("inline" if lockstep else "thread")
            if mode == "thread" and tasks:
                self._workers[g.name] = _Worker(self, g, tasks)
        self.t0 = self._t_start = hal.time_s()
        self.k = 0
        self._perf_start = hal.perf_counter()
        self._started = True
        si = self.cfg.switch_interval_s
        if si is not None and not lockstep and self._saved_switch is None:
            # A thread that holds the GIL keeps it for up to the switch interval
            # after the chain's sleep ends (CPython's default 5 ms: half a tick)
            self._saved_switch = sys.getswitchinterval()
            sys.setswitchinterval(si)
        for t in self.tasks.values():
            if t.state == UNBOUND and t.spec.optional and not t.group.chain:
                t.state = DISABLED
        unbound = [t.name for t in self.chain if t.state == UNBOUND]
        if unbound:
            # An incomplete chain must not fly: failsafe from the start.
            self._chain_fault(None, "chain task never bound: " + ", ".join(unbound))

    def stop(self) -> None:
        """Ask :meth:`run` to return after the current tick (thread-safe)."""
        self._stop = True

    def shutdown(self) -> None:
        """Stop the workers. The outputs are left as they are.

        The end of a run is not a decision about the vehicle: an aircraft
        that is unstable in pitch is lost if its surfaces go to their failsafe
        values in the air. Disarming is the commander's (an explicit, forced
        command in the air) and the HAL's on ``close`` (the process ends).
        """
        for w in self._workers.values():
            w.stop()
        for w in self._workers.values():
            w.thread.join(timeout=0.1)  # a hung task's thread is a daemon: left behind
        self._workers.clear()
        self._perf_end = self.hal.perf_counter()
        if self._saved_switch is not None:
            sys.setswitchinterval(self._saved_switch)
            self._saved_switch = None

    def run(self, duration_s: float | None = None, max_ticks: int | None = None,
            stats_json: str | Path | None = None) -> dict[str, Any]:
        """Tick until ``duration_s`` of HAL time, ``max_ticks`` or :meth:`stop`.

        Writes :meth:`stats` to ``stats_json`` at exit (also after an
        exception) and returns them.
        """
        if not self._started:
            self.start()
        t_end = math.inf if duration_s is None else self.hal.time_s() + duration_s
        n_end = math.inf if max_ticks is None else self.ticks + max_ticks
        self._stop = False
        try:
            while not self._stop and self.ticks < n_end:
                # Half a period of tolerance: deadlines are on a float grid.
                if self.t0 + self.k * self.period > t_end - 0.5 * self.period:
                    break
                self.tick()
        finally:
            self.shutdown()
            stats = self.stats()
            if stats_json is not None:
                write_stats_json(stats, stats_json)
        return stats

    def tick(self) -> None:
        """One base tick: wait for its deadline, then run what is due."""
        hal = self.hal
        period = self.period
        deadline = self.t0 + self.k * period
        hal.sleep_until(deadline)
        if hal.reset_count != self._reset_seen:
            self._on_reset()
            deadline = self.t0
        now = hal.time_s()
        late = now - deadline
        if late >= period:
            # Whole periods missed: count them, drop them, stay on the grid.
            missed = int(late // period)
            self.slips += missed
            self.k += missed
            late -= missed * period
        elif late < -period:
            # Time went back without a reset notice: re-anchor on it.
            self._reanchor(now)
            late = 0.0
        self.jitter.add(late if late > 0.0 else -late)
        self._tick_perf0 = hal.perf_counter()
        k = self.k
        t = self.t0 + k * period
        tick = self.ticks

        # Control chain first.
        cg = self.chain_group
        if k >= self._next_due[cg.name]:
            self._advance_due(cg, k)
            if self.chain_ok:
                # _run_task inlined for the chain (the same clock readings and
                # bookkeeping, without a call per task); a fault goes through it
                perf = hal.perf_counter
                total = 0.0
                for task in self.chain:
                    if task.state != OK:
                        break
                    task.running = True
                    p0 = perf()
                    try:
                        task.fn(t)  # type: ignore[misc]
                    except Exception as exc:  # noqa: BLE001 - isolating any task fault
                        self._task_failed(task, exc, t, p0, True)
                        break
                    dt = perf() - p0
                    task.running = False
                    task.last_s = dt
                    task.hist.add(dt)
                    task.last_ok_tick = tick
                    if dt > task.spec.budget_s:
                        if not self._overrun(task, t, True):
                            break
                    else:
                        task.consecutive_overruns = 0
                    total += dt
                else:
                    self.chain_hist.add(total)
            else:
                self._maybe_restart(self.chain, t)
                # Keep refreshing the failsafe outputs while the chain is down.
                hal.write_actuators(hal.limits.failsafe)

        # Lower-rate groups after the chain.
        admit = self.cfg.admission and not hal.lockstep
        budget_left = self.cfg.tick_fraction * period
        for g, tasks in self._others:
            worker = self._workers.get(g.name)
            if worker is not None:
                if k < self._next_due[g.name]:
                    continue
                self._advance_due(g, k)
                self._maybe_restart(tasks, t)
                if not worker.post(t, tick):
                    self._group_skips[g.name] += 1
                    for task in tasks:
                        task.skips += 1
                continue
            if k >= self._next_due[g.name]:
                self._advance_due(g, k)
                self._maybe_restart(tasks, t)
                for task in tasks:
                    if task.pending:
                        task.skips += 1  # still deferred from the last period
                    task.pending = True
            for task in tasks:
                if not task.pending:
                    continue
                if task.state != OK:
                    task.pending = False
                    continue
                if admit and (hal.perf_counter() - self._tick_perf0
                              + task.spec.budget_s > budget_left):
                    task.deferrals += 1
                    continue
                task.pending = False
                self._run_task(task, t, tick, False)

        if tick % self._health_div == 0:
            self._health_check()
        self.k += 1
        self.ticks += 1

    # ----------------------------------------------------------------- helpers
    def _advance_due(self, g: GroupSpec, k: int) -> None:
        nxt = self._next_due[g.name]
        # Skip every period already passed (after a slip): no bursts.
        self._next_due[g.name] = nxt + g.divisor * (1 + (k - nxt) // g.divisor)

    def _reanchor(self, now: float) -> None:
        self.t0 = now
        self.k = 0
        for g in self.cfg.groups:
            self._next_due[g.name] = g.offset

    def _on_reset(self) -> None:
        self._reset_seen = self.hal.reset_count
        self.resets += 1
        # Keep the time flown before the reset for sim_time_s.
        self._t_flown += self.t0 + (self.k - 1) * self.period - self._t_start
        self._reanchor(self.hal.time_s())
        self._t_start = self.t0
        self._event("reset", None, None)
        for task in self.tasks.values():
            if task.reset is not None and task.state in (OK, RESTARTING):
                try:
                    task.reset()
                except Exception as exc:  # noqa: BLE001 - any task fault is isolated
                    self._task_error(task, exc, self.t0, in_chain=task.group.chain)

    def _run_task(self, task: Task, t: float, tick: int, in_chain: bool) -> bool:
        """Run one task with timing and fault isolation; False if it failed."""
        if task.state != OK:
            return False
        hal = self.hal
        task.running = True
        p0 = hal.perf_counter()
        try:
            task.fn(t)  # type: ignore[misc]
        except Exception as exc:  # noqa: BLE001 - isolating any task fault is the point
            self._task_failed(task, exc, t, p0, in_chain)
            return False
        dt = hal.perf_counter() - p0
        task.running = False
        task.last_s = dt
        task.hist.add(dt)
        task.last_ok_tick = tick
        if dt > task.spec.budget_s:
            return self._overrun(task, t, in_chain)
        task.consecutive_overruns = 0
        return True

    def _task_failed(self, task: Task, exc: BaseException, t: float, p0: float,
                     in_chain: bool) -> None:
        task.running = False
        task.hist.add(self.hal.perf_counter() - p0)
        self._task_error(task, exc, t, in_chain)

    def _overrun(self, task: Task, t: float, in_chain: bool) -> bool:
        """A run over its budget: counted; False when it isolates the task."""
        task.overruns += 1
        self.overruns += 1
        task.consecutive_overruns += 1
        lim = task.spec.overrun_limit
        if lim and task.consecutive_overruns >= lim:
            self._isolate(task, t, in_chain, "overrun", None)
            return False
        return True

    def _task_error(self, task: Task, exc: BaseException, t: float, in_chain: bool) -> None:
        task.errors += 1
        task.last_error = exc
        self._isolate(task, t, in_chain, "error", exc)

    def _isolate(self, task: Task, t: float, in_chain: bool, why: str,
                 exc: BaseException | None) -> None:
        spec = task.spec
        if spec.on_error == "restart" and task.restarts < spec.max_restarts:
            task.state = RESTARTING
            task.restart_at_t = t + spec.restart_delay_s
        else:
            task.state = ISOLATED
        self._event(why, task, exc)
        if in_chain:
            self._chain_fault(task, f"{task.name}: {why}")

    def _chain_fault(self, task: Task | None, reason: str) -> None:
        self.chain_ok = False
        self.chain_faults += 1
        self.hal.failsafe(reason)
        self._event("chain_fault", task, None, reason)

    def _maybe_restart(self, tasks: list[Task], t: float) -> None:
        restarted = False
        for task in tasks:
            if task.state == RESTARTING and t >= task.restart_at_t:
                task.restarts += 1
                try:
                    if task.reset is not None:
                        task.reset()
                except Exception as exc:  # noqa: BLE001
                    task.errors += 1
                    task.last_error = exc
                    task.state = ISOLATED
                    self._event("restart_failed", task, exc)
                    continue
                task.state = OK
                task.consecutive_overruns = 0
                restarted = True
                self._event("restart", task, None)
        if restarted and tasks and tasks[0].group.chain:
            # The chain computes again; outputs stay in failsafe until the
            # HAL is re-armed, which is a decision for mode logic, not us.
            self.chain_ok = all(tk.state == OK for tk in self.chain)

    def _health_check(self) -> None:
        for task in self.tasks.values():
            status = self._task_health(task)
            if self._health_state.get(task.name) != status:
                self._health_state[task.name] = status
                if status != OK or task.name in self._seen_health:
                    self._event("health", task, None, status)
                self._seen_health.add(task.name)

    def _task_health(self, task: Task) -> str:
        if task.state != OK:
            return task.state
        if task.group.chain and not self.chain_ok:
            return OK  # not run because the chain is down; reported as chain_fault
        limit = self.cfg.stale_periods * task.group.divisor
        since = task.last_ok_tick if task.last_ok_tick >= 0 else -1
        age = self.ticks - since if since >= 0 else self.ticks + 1
        if age > limit and self.ticks >= task.group.offset + limit:
            return "stale" if since >= 0 else "never_ran"
        return OK

    def health(self) -> dict[str, str]:
        """Current health of every task: ok, stale, never_ran, isolated,
        restarting or unbound."""
        return {name: self._task_health(t) for name, t in self.tasks.items()}

    def _event(self, kind: str, task: Task | None, exc: BaseException | None,
               detail: str | None = None) -> None:
        # Exceptional path only: formatting here is fine.
        ev = {"kind": kind, "tick": self.ticks, "t": self.t0 + self.k * self.period,
              "task": task.name if task is not None else None}
        if exc is not None:
            ev["error"] = f"{type(exc).__name__}: {exc}"
        if detail is not None:
            ev["detail"] = detail
        self.events.append(ev)
        self.event_count += 1
        if self.on_event is not None:
            try:
                self.on_event(ev)
            except Exception:  # noqa: BLE001 - a reporting hook must not kill the loop
                pass

    # ------------------------------------------------------------------ stats
    def stats(self) -> dict[str, Any]:
        """Statistics (the JSON contract of ``--stats-json``), times in us."""
        tasks = {}
        for name, t in self.tasks.items():
            h = t.hist
            tasks[name] = {
                "mean_us": h.sum / h.n * 1e6 if h.n else 0.0,
                "p99_us": h.quantile(0.99) * 1e6,
                "max_us": h.max * 1e6,
                "overruns": t.overruns,
                "errors": t.errors,
                "runs": h.n,
                "budget_us": t.spec.budget_s * 1e6,
                "group": t.group.name,
                "state": t.state,
                "health": self._task_health(t),
                "restarts": t.restarts,
                "skips": t.skips,
                "deferrals": t.deferrals,
                "last_error": (f"{type(t.last_error).__name__}: {t.last_error}"
                               if t.last_error is not None else None),
            }
        j = self.jitter
        c = self.chain_hist
        end = self._perf_end if self._perf_end is not None else self.hal.perf_counter()
        return {
            "tasks": tasks,
            "slips": self.slips,
            "jitter_us": {"p50": j.quantile(0.5) * 1e6, "p99": j.quantile(0.99) * 1e6,
                          "max": j.max * 1e6},
            "chain_us": {"mean": c.sum / c.n * 1e6 if c.n else 0.0, "p50": c.quantile(0.5) * 1e6,
                         "p99": c.quantile(0.99) * 1e6, "max": c.max * 1e6, "runs": c.n},
            "ticks": self.ticks,
            "sim_time_s": (self._t_flown + self.hal.time_s() - self._t_start
                           if self._started else 0.0),
            "wall_time_s": end - self._perf_start if self._started else 0.0,
            "base_rate_hz": self.cfg.base_rate_hz,
            "resets": self.resets,
            "chain_ok": self.chain_ok,
            "chain_faults": self.chain_faults,
            "group_skips": dict(self._group_skips),
            # outputs latched at failsafe by a fault (being disarmed is not one)
            "failsafe": self.hal.faulted,
            "failsafe_reason": self.hal.failsafe_reason if self.hal.faulted else None,
            "armed": bool(self.hal.armed),
            "events": list(self.events),
        }


def write_stats_json(stats: dict[str, Any], path: str | Path) -> None:
    """Write :meth:`Executive.stats` as JSON (infinities as null)."""

    def clean(o: Any) -> Any:
        if isinstance(o, float) and not math.isfinite(o):
            return None
        if isinstance(o, dict):
            return {k: clean(v) for k, v in o.items()}
        if isinstance(o, list):
            return [clean(v) for v in o]
        return o

    Path(path).write_text(json.dumps(clean(stats), indent=2) + "\n")


def add_stats_argument(parser: argparse.ArgumentParser) -> None:
    """Add ``--stats-json FILE`` to a command that runs the executive."""
    parser.add_argument("--stats-json", metavar="FILE", default=None,
                        help="write executive statistics (JSON) at exit")
