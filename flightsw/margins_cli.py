"""``python -m flightsw margins``: stability margins of the ``lq-alloc`` loop as it flies.

At one flight condition (``--alt M --mach M``, default 5000 m Mach 0.45) or
at every node of a flight config's gain schedule (``--schedule``): the loop
at a time gain and phase margins at each actuator input and at the
symmetric (pitch) and antisymmetric (roll) elevon, the multi-loop disk
margins at the input and the output, and the delay margin, against the
MIL-F-9490D bar (6 dB, 45 deg; the issue's disk and delay targets).
``--sim-check`` confirms the pitch loop's gain margins and the delay margin
by flying the nonlinear simulator with the gain or delay inserted. How the
loop is built: :mod:`flightsw.control.margins`, docs/margins.md.

Exit codes: 0 every criterion met; 1 some criterion not met (or a node's
loop unstable); 2 a usage or config error.
"""

from __future__ import annotations

import json
import math
import sys
import time

from flightsw.launch import EXIT_USAGE, Parser, command_name

NAME = "flightsw margins"
#: MIL-F-9490D's gain and phase margins for each loop, and the issue's disk and delay targets
GM_DB, PM_DEG, DISK_DB, DISK_DEG, DELAY_MS = 6.0, 45.0, 6.0, 36.0, 30.0


def _err(msg: str) -> int:
    print(f"{NAME}: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _finite(text: str, what: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{what}: expected a number, got {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{what}: expected a finite number, got {text!r}")
    return v


def criteria(node: dict) -> list[str]:
    """The criteria a node fails (empty: all met). The flap, never moved, has no loop."""
    if not node.get("stable", False):
        return ["closed loop unstable"]
    bad = []
    for name, m in node["inputs"].items():
        if name == "flap":
            continue
        for key, lim, unit in (("gm_up_db", GM_DB, "dB"), ("gm_down_db", GM_DB, "dB"),
                               ("pm_deg", PM_DEG, "deg")):
            v = m[key]
            if v is not None and v < lim:
                bad.append(f"{name} {key} {v:.1f} < {lim:g} {unit}")
    for key, lim in (("disk_margin_db", DISK_DB), ("disk_margin_deg", DISK_DEG),
                     ("delay_margin_ms", DELAY_MS)):
        v = node[key]
        if v is not None and v < lim:
            bad.append(f"{key} {v:.1f} < {lim:g}")
    return bad


def _fmt(v) -> str:
    return "inf" if v is None else f"{v:.1f}"


def _print_node(n: dict) -> None:
    print(f"{n['weights']} at {n['alt_m']:g} m Mach {n['mach']:g} (plant {n['plant']}, "
          f"actuator feedback {n['actuator_feedback']}):")
    if not n["stable"]:
        print(f"  closed loop UNSTABLE (spectral radius {n['closed_loop_spectral_radius']:.6f})")
        return
    print(f"  {'loop':13s} {'GM up dB':>9s} {'GM down dB':>11s} {'PM deg':>7s} "
          f"{'wc rad/s':>9s} {'delay ms':>9s}")
    for name, m in n["inputs"].items():
        dm = m["delay_margin_s"]
        print(f"  {name:13s} {_fmt(m['gm_up_db']):>9s} {_fmt(m['gm_down_db']):>11s} "
              f"{_fmt(m['pm_deg']):>7s} {_fmt(m['wc_rad_s']):>9s} "
              f"{_fmt(None if dm is None else dm * 1000):>9s}")
    print(f"  disk margin at the input  +-{_fmt(n['disk_margin_db'])} dB, "
          f"+-{_fmt(n['disk_margin_deg'])} deg (alpha {n['disk_margin_alpha']:.3f} at "
          f"{n['disk_margin_w_rad_s']:.2f} rad/s)")
    if "output_disk_margin_db" in n:
        print(f"  disk margin at the output +-{_fmt(n['output_disk_margin_db'])} dB, "
              f"+-{_fmt(n['output_disk_margin_deg'])} deg ({len(n['outputs'])} outputs)")
    print(f"  delay margin {_fmt(n['delay_margin_ms'])} ms (least phase margin over "
          f"crossover of the loops); {n['delay_ticks_all_inputs']} ticks at every input "
          f"destabilise; {n['nav_delay_ticks']} ticks of nav-input delay (state, air data "
          f"and thrust late, surfaces current) destabilise")
    bad = criteria(n)
    print("  MIL-F-9490D / issue 14: " + ("met" if not bad else "NOT met: " + "; ".join(bad)))
    for c in n.get("sim_check", []):
        what = (f"{c['nav_delay_ticks']} ticks of nav delay" if c["nav_delay_ticks"]
                else f"pitch gain {c['gain']:.3f}" if c["delay_ticks"] == 0
                else f"{c['delay_ticks']} ticks of delay")
        print(f"  sim check: {what}: rate peak {c['peak_rate_first_s']:.2e} -> "
              f"{c['peak_rate_last_s']:.2e} rad/s over {c['duration_s']:.1f} s"
              f"{' DIVERGED' if c['diverged'] else ''} ({c['expect']} on the "
              f"{c['margin_plant']} margins: {'confirmed' if c['confirmed'] else 'NOT confirmed'})")


def _persists(r: dict) -> bool:
    """A ``sim_check`` flight whose oscillation did not die out: it grew, diverged, or
    holds its amplitude (the last second's peak at least 90 % of the one before and 1 %
    of the kick's). Beyond the upward gain margin (a crossing near the Nyquist
    frequency) the nonlinear flight settles into an oscillation of constant amplitude,
    a limit cycle, instead of diverging."""
    return (r["growth"] >= 1.0 or r["diverged"]
            or (r["growth_last_s"] >= 0.9 and r["growth"] >= 0.01))


def _sim_checks(M, n: dict, sched, loop) -> list[dict]:
    """Fly the pitch loop just inside and outside its gain margins, and the delay.

    Against the margins of the plant the simulator has (:data:`M.SIM_PLANT`).
    """
    out = []
    if n["plant"] != M.SIM_PLANT:
        loop = M.node_loop(n["weights"], n["alt_m"], n["mach"], loop.dt, M.SIM_PLANT,
                           n["actuator_feedback"], sched=sched)
        n = M.analyse(loop, output_disk=False)
    m = n["inputs"]["pitch"]
    for key, sign in (("gm_down_db", -1.0), ("gm_up_db", 1.0)):
        db = m[key]
        if db is None:
            continue
        for f, expect in ((0.9, "inside: decays"), (1.1, "outside: grows or persists")):
            g = 10.0 ** (sign * f * db / 20.0)
            r = M.sim_check(n["weights"], "pitch", g, 0, n["alt_m"], n["mach"],
                            actuator_feedback=n["actuator_feedback"], sched=sched)
            r.update({"expect": expect, "margin_plant": M.SIM_PLANT, "margin_db": db,
                      "confirmed": _persists(r) == (f > 1.0)})
            out.append(r)
    # whole ticks either side of the linear answer: at every input, and on the nav input
    for key, arg in (("delay_ticks_all_inputs", "delay_ticks"),
                     ("nav_delay_ticks", "nav_delay_ticks")):
        d = n[key]
        if not d:
            continue
        for k, expect in ((d - 1, "inside: decays"), (d, "outside: grows")):
            if k > 0:
                r = M.sim_check(n["weights"], "pitch", 1.0, alt_m=n["alt_m"], mach=n["mach"],
                                actuator_feedback=n["actuator_feedback"], sched=sched,
                                **{arg: k})
                grows = r["growth"] > 1.0 or r["diverged"]
                r.update({"expect": expect, "margin_plant": M.SIM_PLANT,
                          "confirmed": grows == (k == d)})
                out.append(r)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m flightsw margins ...``; returns the exit code."""
    from flightsw.control import margins as M

    ap = Parser(
        prog=f"{command_name()} margins",
        description="Stability margins of the lq-alloc loop as it flies (the design model, "
                    "its gain, the allocator unsaturated, the servo and engine handling, "
                    "100 Hz zero-order hold), broken at the actuator inputs.",
        epilog="exit codes: 0 every criterion met (each loop 6 dB / 45 deg, input disk margin "
               "6 dB / 36 deg, delay margin 30 ms); 1 some criterion not met; 2 a usage or "
               "config error. See docs/margins.md.")
    ap.add_argument("--weights", help="LQ weight set (config/control/lq.yaml; default: the "
                                      "flight config's)")
    ap.add_argument("--alt", metavar="M", help="altitude, m (with --mach; default 5000)")
    ap.add_argument("--mach", metavar="M", help="Mach number (with --alt; default 0.45)")
    ap.add_argument("--schedule", action="store_true",
                    help="every node of the flight config's gain schedule")
    ap.add_argument("--config", default="sitl", metavar="FLIGHTCFG",
                    help="flight config for the grid and default weights (default: %(default)s)")
    ap.add_argument("--plant", default="physical", choices=M.PLANTS,
                    help="physical: servos and engine move within the tick (default); "
                         "sim-step: the simulator's present step")
    ap.add_argument("--feedback", default=None, choices=M.ACTUATOR_FEEDBACK,
                    help="the controller's servo/engine states (default: the weight set's)")
    ap.add_argument("--no-output-disk", action="store_true",
                    help="skip the output disk margin (the slowest part)")
    ap.add_argument("--sim-check", action="store_true",
                    help="fly the nonlinear simulator just inside and outside the pitch "
                         "loop's gain margins and the delay margin")
    ap.add_argument("--json", action="store_true", help="print JSON")
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        if a.schedule and (a.alt is not None or a.mach is not None):
            return _err("--schedule takes no --alt/--mach")
        if (a.alt is None) != (a.mach is None):
            return _err("--alt and --mach go together")
        from flightsw.control import artifact as art
        from flightsw.control.weights import load_weights

        spec = art.flight_schedule_spec(a.config)
        weights = a.weights or spec.weights
        w = load_weights(weights)  # ConfigError names the file and key
        if a.schedule:
            points = [(float(h), float(m)) for h in spec.alts for m in spec.machs]
        elif a.alt is not None:
            h = _finite(a.alt, "--alt")
            m = _finite(a.mach, "--mach")
            if not 0.0 <= h <= 20000.0:
                return _err(f"--alt: {h:g} m is outside 0..20000 m")
            if not 0.05 <= m <= 0.95:
                return _err(f"--mach: {m:g} is outside 0.05..0.95")
            points = [(h, m)]
        else:
            points = [(5000.0, 0.45)]
        feedback = a.feedback or w.actuator_feedback
        if a.sim_check and feedback not in ("model", "measured"):
            return _err(f"--sim-check: the controller flies 'model' or 'measured' feedback, "
                        f"not {feedback!r} (analysis only)")
        nodes = []
        t0 = time.monotonic()
        for h, m in points:
            from flightsw.control.design import build_schedule
            from src_common.config import load_airframe

            af = load_airframe(spec.airframe)
            sched = build_schedule(af, "lq-alloc", w, [h], [m], spec.dt)
            loop = M.node_loop(weights, h, m, spec.dt, a.plant, feedback, spec.airframe,
                               sched=sched)
            n = M.analyse(loop, output_disk=not a.no_output_disk)
            n["criteria_failed"] = criteria(n)
            if a.sim_check and n["stable"]:
                n["sim_check"] = _sim_checks(M, n, sched, loop)
            nodes.append(n)
            if not a.json:
                _print_node(n)
        ok = all(not n["criteria_failed"] for n in nodes)
        if a.json:
            print(json.dumps({"weights": weights, "plant": a.plant, "actuator_feedback": feedback,
                              "criteria": {"gm_db": GM_DB, "pm_deg": PM_DEG,
                                           "disk_margin_db": DISK_DB,
                                           "disk_margin_deg": DISK_DEG,
                                           "delay_margin_ms": DELAY_MS},
                              "met": ok, "nodes": nodes,
                              "wall_s": time.monotonic() - t0}, indent=1))
        return 0 if ok else 1
    except ValueError as exc:  # ConfigError, ScheduleError, bad numbers: one line
        return _err(str(exc))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
