# Flight executive (flightsw/executive.py, docs/executive.md).
# One base tick; every group's rate must divide the base rate.
base_rate_hz: 100.0
# Jitter = how late a tick starts after its absolute deadline t0 + k/base_rate.
jitter: {bin_us: 20.0, bins: 500}          # 0..10 ms in 20 us bins; the last bin is overflow
# Task execution-time histogram: geometric bins (p99 resolution about 12 %).
exec_hist: {min_us: 1.0, max_us: 10000000.0, bins: 140}
health:
  rate_hz: 1.0          # how often the executive checks every task in
  stale_periods: 3      # no completed run for this many of its own periods -> stale
# Outside lockstep, an inline low-rate task is deferred to a later tick when
# it would not fit in what is left of this tick (elapsed + budget).
inline_admission: {enabled: true, tick_fraction: 0.8}
max_events: 200
# Outside lockstep: the interpreter's thread switch interval during a run. A
# worker thread (the ground link, telemetry, the log) holding the GIL keeps it
# up to this long after the chain's sleep ends; CPython's default is 5 ms,
# half a tick. Measured (a thread busy in Python, 100 Hz sleeps): wake-up
# lateness median 5.2 ms at 5 ms, 0.68 ms at 0.5 ms. Omit to leave it as is.
gil_switch_interval_us: 500.0
groups:
  # chain: the control chain, run first every due tick, tasks in `order`.
  control: {rate_hz: 100.0, chain: true}
  # mode: inline (after the chain, same tick), thread (worker thread, result
  # picked up later), auto (inline when the HAL is lockstep, else thread).
  telemetry: {rate_hz: 20.0, mode: auto, offset: 1}
  flight_log: {rate_hz: 10.0, mode: auto, offset: 2}
  health: {rate_hz: 1.0, mode: auto, offset: 3}
  # the MAVLink ground link (flightsw/link, docs/link.md): inline every other
  # tick in lockstep (deterministic; 50 Hz is the fastest stream rate allowed);
  # in real time the link runs on a thread of its own woken by its socket, and
  # this task only checks that thread in
  link: {rate_hz: 50.0, mode: inline, offset: 1}
tasks:
  # budget_us: time budget; a run over it is an overrun.
  # on_error: isolate (disable for good) | restart (reset hook, re-enable
  # after restart_delay_s, at most max_restarts times).
  # overrun_limit: consecutive overruns that isolate the task (0: never).
  nav_input:       {group: control, order: 0, budget_us: 300.0}
  commander:       {group: control, order: 1, budget_us: 200.0}
  guidance:        {group: control, order: 2, budget_us: 1000.0}
  controller:      {group: control, order: 3, budget_us: 2000.0}
  allocator:       {group: control, order: 4, budget_us: 500.0}
  controller_update: {group: control, order: 5, budget_us: 200.0}
  actuator_output: {group: control, order: 6, budget_us: 500.0}
  telemetry:       {group: telemetry, order: 0, budget_us: 2000.0, on_error: restart,
                    max_restarts: 3, restart_delay_s: 1.0, overrun_limit: 20}
  # every control tick's record from the ring to the flight log (flightsw/flightlog)
  flight_log:      {group: flight_log, order: 0, budget_us: 5000.0, on_error: restart,
                    max_restarts: 3, restart_delay_s: 1.0}
  health_report:   {group: health, order: 0, budget_us: 5000.0, on_error: restart,
                    max_restarts: 3, restart_delay_s: 2.0}
  # the ground link: bound only when a launcher runs one (flightsw sitl, flightsw run)
  link:            {group: link, order: 0, budget_us: 3000.0, on_error: restart, optional: true,
                    max_restarts: 3, restart_delay_s: 1.0}
