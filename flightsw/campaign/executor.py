"""Running a campaign's runs on Ray, streaming the records to ``runs.jsonl``.

Ray is an optional extra (``pip install "src-flight[campaign]"``, or ``pip
install ray``): :func:`import_ray` raises :class:`flightsw.launch.Unavailable`
with the install line when it is missing. Local by default (``ray.init`` with
``num_cpus=workers`` starts a private cluster on this machine), or an existing
cluster by its address. When Ray is already initialised in this process (a
test's cluster) it is used as it is and left running.

The records are appended to ``OUT/runs.jsonl`` one line each, flushed, as
they arrive: a campaign stopped by Ctrl-C or SIGTERM (or killed) keeps every
finished run, and :func:`run_campaign` with ``resume=True`` flies only the
missing ones. ``OUT/campaign.json`` records which campaign the folder holds
(its digest): a resume of another campaign is refused.

This is launcher code: it reads the wall clock for the progress line.
"""

from __future__ import annotations

import json
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from flightsw.launch import Unavailable, UsageError

INSTALL_HINT = ('Ray is not installed: pip install "src-flight[campaign]" (or pip install '
                '"ray>=2.9") into this environment')
RUNS_FILE = "runs.jsonl"
CAMPAIGN_FILE = "campaign.json"


def import_ray() -> Any:
    """The ``ray`` module, or :class:`Unavailable` naming how to install it."""
    try:
        import ray
    except ImportError as exc:
        import importlib.util

        if importlib.util.find_spec("ray") is None:
            raise Unavailable(INSTALL_HINT) from None
        # installed, but its import failed: say why rather than "not installed"
        raise Unavailable(f"Ray is installed but cannot be imported: {exc}") from None
    return ray


def read_runs(out: Path) -> dict[int, dict[str, Any]]:
    """The records in ``out/runs.jsonl`` by index (a torn last line is ignored)."""
    path = Path(out) / RUNS_FILE
    recs: dict[int, dict[str, Any]] = {}
    if not path.exists():
        return recs
    with path.open(encoding="utf-8") as f:
        for line in f:
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by a kill: that run is flown again
            if isinstance(r, dict) and isinstance(r.get("index"), int):
                recs[r["index"]] = r
    return recs


def _drop_torn_tail(path: Path) -> None:
    """Cut a last line a kill left without its newline (new records start on a line)."""
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def prepare_out(campaign: Any, out: Path, resume: bool) -> dict[int, dict[str, Any]]:
    """Check ``out`` for this campaign; returns the records already there (``resume``).

    Raises
    ------
    UsageError
        ``out`` holds runs and ``resume`` is not set, or it holds another
        campaign (a different digest or seed).
    """
    meta_path = out / CAMPAIGN_FILE
    runs_path = out / RUNS_FILE
    meta = {"name": campaign.name, "source": campaign.source, "digest": campaign.digest,
            "seed": campaign.seed, "runs": campaign.runs}
    if runs_path.exists() and runs_path.stat().st_size and not resume:
        raise UsageError(f"--out {out}: holds the runs of a campaign ({RUNS_FILE}); --resume "
                         "finishes it, or choose another folder")
    if resume and meta_path.exists():
        old = json.loads(meta_path.read_text(encoding="utf-8"))
        if old.get("digest") != campaign.digest:
            raise UsageError(f"--resume: {out} holds campaign {old.get('name')!r} "
                             f"({old.get('source')}, digest {old.get('digest')}), not this "
                             f"file (digest {campaign.digest}): the file changed or it is "
                             "another campaign")
    meta_path.write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    if resume and runs_path.exists():
        _drop_torn_tail(runs_path)
    # a run whose worker was lost (a stop's Ctrl-C reaches the workers too) was not
    # flown: a resume flies it again (the later record replaces it)
    return ({i: r for i, r in read_runs(out).items()
             if i < campaign.runs and not str(r.get("error") or "").startswith("worker:")}
            if resume else {})


@dataclass
class Tally:
    """The running counts of the progress line."""

    total: int
    done: int = 0
    failed: int = 0
    running: int = 0
    started_s: float = 0.0
    new: int = 0

    def line(self, now: float) -> str:
        rate = f"{100.0 * (self.done - self.failed) / self.done:.1f} %" if self.done else "-"
        el = now - self.started_s
        rpm = 60.0 * self.new / el if el > 0 and self.new else 0.0
        left = self.total - self.done
        eta = f", ETA {left / rpm:.1f} min" if rpm > 0 and left else ""
        return (f"{self.done}/{self.total} done, {self.failed} failed, success {rate}, "
                f"{self.running} running, {rpm:.1f} runs/min{eta}")


class _Stop:
    """SIGINT / SIGTERM set a flag; the loop stops cleanly at its next wait."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._old: dict[int, Any] = {}

    def __enter__(self) -> _Stop:
        for s in (signal.SIGINT, signal.SIGTERM):
            self._old[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt  # a second signal: stop now
        self.signum = signum


def _remote_run(campaign: Any, index: int) -> dict[str, Any]:
    from flightsw.campaign.run import fly_run

    return fly_run(campaign, index)


def run_campaign(campaign: Any, out: Path, workers: int | None = None,
                 address: str | None = None, resume: bool = False,
                 say: Callable[[str], None] | None = None,
                 indices: list[int] | None = None) -> dict[str, Any]:
    """Fly the campaign's missing runs on Ray; returns what happened.

    Parameters
    ----------
    campaign
        :class:`flightsw.campaign.spec.Campaign`.
    out
        The output folder (created).
    workers
        Local cluster: its CPUs (default: all of this machine's). An existing
        cluster: at most this many runs at once (default: its CPUs).
    address
        An existing Ray cluster (``ray://host:10001``, ``host:6379`` or
        ``auto``); None starts a local one.
    resume
        Keep the runs already in ``out/runs.jsonl`` and fly only the others.
    say
        Where the progress line goes (default: stderr, rewritten in place on a
        terminal).
    indices
        Fly only these runs (default: all of them).

    Returns
    -------
    dict
        ``records`` (every record in ``out``, by index), ``flown`` (this
        call's), ``stopped_by`` (a signal's name or None), ``wall_s``,
        ``workers`` (CPUs of the cluster used).
    """
    ray = import_ray()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = prepare_out(campaign, out, resume)
    todo = [i for i in (range(campaign.runs) if indices is None else indices)
            if i not in records]
    tally = Tally(total=campaign.runs if indices is None else len(todo) + len(
        [i for i in indices if i in records]))
    tally.done = len(records) if indices is None else tally.total - len(todo)
    tally.failed = sum(1 for r in records.values() if not r["passed"]) if indices is None else 0
    tty = sys.stderr.isatty()
    last_say = [0.0]

    def progress(final: bool = False) -> None:
        now = time.monotonic()
        if not final and not tty and now - last_say[0] < 5.0:
            return
        last_say[0] = now
        text = f"campaign {campaign.name}: {tally.line(now)}"
        if say is not None:
            say(text)
        elif tty:
            print("\r" + text + "\033[K", end="\n" if final else "", file=sys.stderr,
                  flush=True)
        else:
            print(text, file=sys.stderr, flush=True)

    started_here = False
    if not ray.is_initialized():
        import logging

        kw: dict[str, Any] = {"logging_level": logging.ERROR, "log_to_driver": False,
                              "configure_logging": True}
        try:
            if address:
                ray.init(address=address, **kw)
            else:
                ray.init(num_cpus=workers, include_dashboard=False, **kw)
        except Exception as exc:  # noqa: BLE001 - Ray raises many kinds; say it in one line
            where = f"the Ray cluster at {address}" if address else "a local Ray cluster"
            raise Unavailable(f"cannot start {where}: {type(exc).__name__}: "
                              f"{str(exc).splitlines()[0] if str(exc) else ''}") from None
        started_here = True
    cpus = int(ray.cluster_resources().get("CPU", 1))
    slots = max(1, min(cpus, workers) if (workers and address) else cpus)
    tally.started_s = time.monotonic()
    remote = ray.remote(num_cpus=1, max_retries=0)(_remote_run)
    stop = _Stop()
    pending: dict[Any, int] = {}
    flown: list[int] = []
    t0 = time.monotonic()
    try:
        with stop, (out / RUNS_FILE).open("a", encoding="utf-8") as sink:
            camp_ref = ray.put(campaign)
            queue = list(todo)
            while (queue or pending) and stop.signum is None:
                while queue and len(pending) < 2 * slots:
                    i = queue.pop(0)
                    pending[remote.remote(camp_ref, i)] = i
                tally.running = min(len(pending), slots)
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=0.5)
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        rec = ray.get(ref)
                    except Exception as exc:  # noqa: BLE001 - a worker lost: a failed run
                        if stop.signum is not None:
                            continue  # lost to the stop itself: left for --resume
                        from flightsw.campaign.sampling import sample

                        rec = {"index": i, "params": sample(campaign, i), "metrics": {},
                               "passed": False, "error": f"worker: {type(exc).__name__}",
                               "failures": [f"error: worker: {type(exc).__name__}"],
                               "wall_s": None, "host": None}
                    sink.write(json.dumps(rec, allow_nan=False) + "\n")
                    sink.flush()
                    records[i] = rec
                    flown.append(i)
                    tally.done += 1
                    tally.new += 1
                    tally.failed += 0 if rec["passed"] else 1
                progress()
    except KeyboardInterrupt:
        stop.signum = stop.signum or signal.SIGINT
    finally:
        for ref in pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001, S110 - best effort at shutdown
                pass
        tally.running = 0
        progress(final=True)
        if started_here:
            ray.shutdown()
    return {"records": dict(sorted(records.items())), "flown": flown,
            "stopped_by": signal.Signals(stop.signum).name if stop.signum else None,
            "wall_s": time.monotonic() - t0, "workers": cpus}
