"""The closed-loop scenario matrix, as a markdown table beside the thesis' numbers.

Usage::

    python benchmarks/scenarios.py [--json] [--quick] [--jobs N] [--duration S]
                                   [--scenario NAME ...] [--arch A ...]
    python benchmarks/scenarios.py --seeds N [--start rest|stationary ...] [--jobs N] [--json]

Flies every scenario (``hold``, ``descent-10``, ``descent-2.7``, ``turn``) for
every architecture (``thesis-force``, ``thesis-pinv``, ``lq-alloc``), actuator
model (``instant``, ``realistic``) and turbulence level (``none``,
``moderate``) with :func:`flightsw.scenario.fly`, the same code as
``python -m flightsw scenario NAME --arch A --actuators M --turbulence L
--json``, and prints the key metrics: max / mean / rms altitude error, max
path error, attitude settling time, limit violations, max thrust, with the
thesis' statement for that architecture (the scenario YAML's ``thesis:``
block: force-input, pseudo-inverse, integral action).

A flight the simulator stops early (state non-finite or altitude below 0;
``duration_s`` shorter than the scenario's) is shown as ``diverged at t =
...``; one that runs to the end with an altitude error above 1 km as
``departed``: its metrics are the size of a tumble, not tracking errors.

``--quick``: the 60 s ``hold`` only, for the four combinations that matter
most (ours calm and in moderate turbulence, the thesis' two with instant
actuators). ``--duration`` overrides every scenario's length (tests). The
turbulence seed is 0 (``--seed``).

``--seeds N``: the issue's turbulent targets over seeds ``0..N-1`` (ours,
realistic actuators, moderate turbulence): ``hold`` (max < 2 m) and
``descent-2.7`` (mean < 0.5 m, max < 3 m), each with the Dryden filters
starting at rest (the scenarios' default, as the thesis' Simulink blocks) and
stationary (the aircraft engaged inside a gust). Prints the passes, the worst
and median figures, and the seeds that fail.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

SCENARIOS = ("hold", "descent-10", "descent-2.7", "turn")
ARCHS = ("thesis-force", "thesis-pinv", "lq-alloc")
ACTUATORS = ("instant", "realistic")
TURBULENCE = ("none", "moderate")
QUICK = (("hold", "lq-alloc", "realistic", "none"), ("hold", "lq-alloc", "realistic", "moderate"),
         ("hold", "thesis-force", "instant", "none"), ("hold", "thesis-pinv", "instant", "none"))
THESIS_KEY = {"thesis-force": "force-input", "thesis-pinv": "pseudo-inverse",
              "lq-alloc": "integral"}
KEYS = ("max_alt_error_m", "mean_abs_alt_error_m", "rms_alt_error_m", "max_path_error_m",
        "settling_time_s", "limit_violations", "max_thrust_N", "final_alt_m", "duration_s",
        "saturated_fraction", "max_surface_deg")
DEPARTED_M = 1000.0
# the turbulent targets: (scenario, max alt error m, mean abs alt error m)
TARGETS = (("hold", 2.0, None), ("descent-2.7", 3.0, 0.5))
STARTS = ("rest", "stationary")


def fly_seed(case: tuple[str, str, int]) -> dict:
    from flightsw.scenario import fly, load_scenario

    name, start, seed = case
    scn = load_scenario(name)
    m = fly(scn, arch="lq-alloc", actuators="realistic", turbulence="moderate", seed=seed,
            record=False, turbulence_start=start)["metrics"]
    return {"scenario": name, "start": start, "seed": seed,
            "flown_s": m["duration_s"], "planned_s": scn.duration_s,
            **{k: m[k] for k in ("max_alt_error_m", "mean_abs_alt_error_m",
                                 "limit_violations", "max_flap_from_trim_deg")}}


def sweep(n: int, jobs: int, starts: tuple[str, ...] = STARTS) -> list[dict]:
    """Per scenario and start: passes of the targets over seeds 0..n-1."""
    cases = [(name, start, seed) for name, _, _ in TARGETS for start in starts
             for seed in range(n)]
    if jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(jobs) as pool:
            flights = list(pool.map(fly_seed, cases))
    else:
        flights = [fly_seed(c) for c in cases]
    out = []
    for name, max_t, mean_t in TARGETS:
        for start in starts:
            fs = [f for f in flights if f["scenario"] == name and f["start"] == start]
            fail = []
            for f in fs:
                ok = (f["flown_s"] >= f["planned_s"] - 0.015 and f["limit_violations"] == 0
                      and f["max_alt_error_m"] < max_t
                      and (mean_t is None or f["mean_abs_alt_error_m"] < mean_t))
                if not ok:
                    fail.append(f["seed"])
            done = [f for f in fs if f["flown_s"] >= f["planned_s"] - 0.015
                    and f["max_alt_error_m"] < DEPARTED_M]
            mx = sorted(f["max_alt_error_m"] for f in done)
            mn = sorted(f["mean_abs_alt_error_m"] for f in done)
            out.append({"scenario": name, "start": start, "seeds": len(fs),
                        "passed": len(fs) - len(fail), "failed_seeds": fail,
                        "departed": len(fs) - len(done),
                        "worst_max_m": mx[-1] if mx else None,
                        "median_max_m": mx[len(mx) // 2] if mx else None,
                        "worst_mean_m": mn[-1] if mn else None,
                        "target": f"max < {max_t} m" + (f", mean < {mean_t} m" if mean_t else ""),
                        "flights": fs})
    return out


def sweep_table(rows: list[dict]) -> str:
    out = ["| scenario | turbulence start | target | passed | departed | worst max m "
           "| median max m | worst mean m | failing seeds |", "|---" * 9 + "|"]
    for r in rows:
        out.append(f"| {r['scenario']} | {r['start']} | {r['target']} | {r['passed']}/"
                   f"{r['seeds']} | {r['departed']} | {_num(r['worst_max_m'])} | "
                   f"{_num(r['median_max_m'])} | {_num(r['worst_mean_m'])} | "
                   f"{', '.join(map(str, r['failed_seeds'])) or '-'} |")
    return "\n".join(out)


def fly_case(case: tuple[str, str, str, str], duration: float | None = None,
             seed: int = 0) -> dict:
    from flightsw.scenario import fly, load_scenario

    name, arch, act, turb = case
    scn = load_scenario(name)
    row = {"scenario": name, "arch": arch, "actuators": act, "turbulence": turb,
           "thesis": scn.thesis.get(THESIS_KEY[arch], "")}
    w0 = time.perf_counter()
    try:
        m = fly(scn, arch=arch, actuators=act, turbulence=turb, seed=seed,
                duration_s=duration, record=False)["metrics"]
    except Exception as exc:  # noqa: BLE001 - a failed case is a row, not a crash
        row.update(status=f"error: {type(exc).__name__}: {exc}", wall_s=time.perf_counter() - w0)
        return row
    row["wall_s"] = time.perf_counter() - w0
    row.update({k: m[k] for k in KEYS if k in m})
    planned = scn.duration_s if duration is None else duration
    finite = all(isinstance(m.get(k), (int, float)) and math.isfinite(m[k])
                 for k in ("max_alt_error_m", "max_path_error_m"))
    if m["duration_s"] < planned - 1.5 * scn.dt:
        row["status"] = f"diverged at t = {m['duration_s']:.2f} s"
    elif not finite or m["max_alt_error_m"] > DEPARTED_M:
        row["status"] = "departed"
    else:
        row["status"] = "ok"
    return row


def _num(v: float, fmt: str = ".3g") -> str:
    if v is None:
        return ""
    if isinstance(v, float) and not math.isfinite(v):
        return str(v)
    if isinstance(v, float) and abs(v) >= 1e5:
        return f"{v:.1e}"
    return format(v, fmt)


def table(rows: list[dict]) -> str:
    head = ("| scenario | arch | actuators | turbulence | status | max alt err m | mean alt "
            "err m | rms alt err m | max path err m | settling s | limit viol. | max thrust N "
            "| thesis |")
    out = [head, "|" + "---|" * head.count(" | ") + "---|"]
    last = None
    for r in rows:
        # the thesis' statement once per scenario and architecture
        thesis = r["thesis"] if (r["scenario"], r["arch"]) != last else '"'
        last = (r["scenario"], r["arch"])
        if r["status"].startswith("error"):
            cells = [""] * 7
        else:
            cells = [_num(r["max_alt_error_m"]), _num(r["mean_abs_alt_error_m"]),
                     _num(r["rms_alt_error_m"]), _num(r["max_path_error_m"]),
                     _num(r["settling_time_s"], ".1f"), str(r["limit_violations"]),
                     _num(r["max_thrust_N"], ".0f")]
        out.append("| " + " | ".join([r["scenario"], r["arch"], r["actuators"], r["turbulence"],
                                      r["status"], *cells, thesis]) + " |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--quick", action="store_true", help="hold only, four combinations")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--duration", type=float, default=None, help="override every scenario, s")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", nargs="+", default=list(SCENARIOS))
    ap.add_argument("--arch", nargs="+", default=list(ARCHS))
    ap.add_argument("--seeds", type=int, default=None, metavar="N",
                    help="the turbulent targets over seeds 0..N-1")
    ap.add_argument("--start", nargs="+", default=list(STARTS), choices=STARTS,
                    help="turbulence starts for --seeds (default both)")
    a = ap.parse_args(argv)
    if a.seeds is not None:
        w0 = time.perf_counter()
        rows = sweep(a.seeds, a.jobs, tuple(a.start))
        wall = time.perf_counter() - w0
        if a.json:
            print(json.dumps({"sweep": rows, "wall_s": wall}, indent=1))
        else:
            print(sweep_table(rows))
            print(f"\n{sum(r['seeds'] for r in rows)} flights; {wall:.0f} s wall")
        return 0
    if a.quick:
        cases = list(QUICK)
    else:
        cases = [(s, ar, ac, t) for s in a.scenario for ar in a.arch for ac in ACTUATORS
                 for t in TURBULENCE]
    w0 = time.perf_counter()
    if a.jobs > 1:
        from concurrent.futures import ProcessPoolExecutor
        from functools import partial

        with ProcessPoolExecutor(a.jobs) as pool:
            rows = list(pool.map(partial(fly_case, duration=a.duration, seed=a.seed), cases))
    else:
        rows = [fly_case(c, a.duration, a.seed) for c in cases]
    wall = time.perf_counter() - w0
    if a.json:
        print(json.dumps({"rows": rows, "wall_s": wall}, indent=1))
        return 0
    print(table(rows))
    n_ok = sum(r["status"] == "ok" for r in rows)
    print(f"\n{len(rows)} flights, {n_ok} ok, {len(rows) - n_ok} diverged/departed/failed; "
          f"{wall:.0f} s wall")
    return 0


if __name__ == "__main__":
    sys.exit(main())
