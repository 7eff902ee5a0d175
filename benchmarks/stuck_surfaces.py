"""Stuck surfaces: each leg with each surface stuck at its trim, beside the healthy aircraft.

    python benchmarks/stuck_surfaces.py [--scenario NAME ...] [--surface S ...] [--weights W]
                                        [--jobs N] [--json]

For each scenario (default: ``mission``, the default mission's seven legs in
one flight, and ``turn``, the thesis' 300 s turn), each of its legs and each
surface (rudder, elevon_left, elevon_right, flap), the simulator sticks the
surface at the position it has at the start of the leg (in calm air: its trim
position) and the flight software, not told, detects it from the surface
feedback and re-allocates around it (``flightsw.control.stuck``,
``python -m flightsw scenario NAME --stuck SURFACE@T``). The flight ends with
that leg. Each row: the leg's metrics (:func:`flightsw.scenario.leg_metrics`)
healthy and stuck, where the surface stuck, when it was detected, and whether
the aircraft departed (the state diverged) or lost control (bank off its
reference by more than the mission's bank limit). Calm air, ``lq-alloc``, realistic actuators.
``--weights`` flies another ``lq-alloc`` weight set than the scenario's
(``ours-gust``), e.g. ``ours`` (``sitl-ours``). Printed as a Markdown table
(``--json``: the rows).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SURFACES = ("rudder", "elevon_left", "elevon_right", "flap")


def _scenario(name: str, weights: str | None):
    import dataclasses

    from flightsw.scenario import load_scenario

    scn = load_scenario(name)
    if weights is not None:
        scn = dataclasses.replace(scn, weights={**scn.weights, "lq-alloc": weights})
    return scn


def _healthy(name: str, weights: str | None) -> list[dict]:
    from flightsw.guidance import load_mission
    from flightsw.scenario import fly, leg_metrics
    from src_common.config import load_airframe

    scn = _scenario(name, weights)
    m = load_mission(scn.mission)
    r = fly(scn)
    af = load_airframe(scn.airframe)
    starts = list(m.leg_start_s) + [m.duration_s]
    return [{"scenario": name, "leg": k, "kind": m.legs[k].kind, "start_s": starts[k],
             "end_s": starts[k + 1],
             "metrics": leg_metrics(af, r["log"], starts[k], starts[k + 1], scn.dt),
             "departed": r["metrics"]["departed"]}
            for k in range(len(m.legs))]


def _stuck(name: str, weights: str | None, surface: str, t0: float) -> dict:
    from flightsw.scenario import fly

    r = fly(_scenario(name, weights), stuck=(surface, t0), stop_at_leg_end=True)
    return r["metrics"]["stuck"]


def run(scenarios: list[str], surfaces: list[str], jobs: int,
        weights: str | None = None) -> list[dict]:
    from flightsw.guidance import load_mission
    from flightsw.scenario import load_scenario

    rows = []
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        healthy = {n: ex.submit(_healthy, n, weights) for n in scenarios}
        stuck = {}
        for n in scenarios:
            m = load_mission(load_scenario(n).mission)
            for k, t0 in enumerate(m.leg_start_s):
                for s in surfaces:
                    stuck[(n, k, s)] = ex.submit(_stuck, n, weights, s, float(t0))
        for n in scenarios:
            for h in healthy[n].result():
                for s in surfaces:
                    st = stuck[(n, h["leg"], s)].result()
                    rows.append({**h, "surface": s, "healthy": h["metrics"], "stuck": st})
    return rows


def _f(v: float | None, fmt: str = "{:.2f}") -> str:
    return "-" if v is None or v != v else fmt.format(v)


def table(rows: list[dict]) -> str:
    out = ["| scenario | leg | surface | stuck at | detected after | max path error m "
           "healthy / stuck | max alt error m healthy / stuck | max bank error deg "
           "healthy / stuck | surfaces at limits s (stuck) | leg completed |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        h, st = r["healthy"], r["stuck"]
        lm = st.get("leg_metrics", {}) if not st["departed"] else {}  # diverged: no figures
        det = (f"{st['detection_delay_s']:.2f} s" if st["detected"] else "not detected")
        done = ("yes" if st["leg_completed"] else
                "**departed**" if st["departed"] else
                "**lost control**" if st.get("lost_control") else "no")
        out.append(
            f"| {r['scenario']} | {r['leg']} {r['kind']} | {r['surface']} | "
            f"{_f(st['position_deg'])} deg | {det} | "
            f"{_f(h.get('max_path_error_m'))} / {_f(lm.get('max_path_error_m'))} | "
            f"{_f(h.get('max_alt_error_m'))} / {_f(lm.get('max_alt_error_m'))} | "
            f"{_f(h.get('max_bank_error_deg'))} / {_f(lm.get('max_bank_error_deg'))} | "
            f"{_f(lm.get('time_at_limit_s'))} | {done} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", action="append", default=None,
                    help="scenario name (repeatable; default: mission, turn)")
    ap.add_argument("--surface", action="append", default=None, choices=SURFACES,
                    help="surface (repeatable; default: all four)")
    ap.add_argument("--weights", default=None,
                    help="lq-alloc weight set (default: the scenario's, ours-gust)")
    ap.add_argument("--jobs", type=int, default=1, help="flights in parallel (default 1)")
    ap.add_argument("--json", action="store_true", help="print the rows as JSON")
    a = ap.parse_args(argv)
    t = time.monotonic()
    rows = run(a.scenario or ["mission", "turn"], a.surface or list(SURFACES), max(1, a.jobs),
               a.weights)
    if a.json:
        print(json.dumps(rows, indent=1))
    else:
        print(table(rows))
        n = len(rows)
        bad = sum(1 for r in rows if not r["stuck"]["leg_completed"])
        print(f"\n{n} stuck flights, {n - bad} legs completed, {bad} not; "
              f"{time.monotonic() - t:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
