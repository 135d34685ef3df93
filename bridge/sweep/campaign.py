"""A Monte Carlo campaign: every draw of a sweep flown closed loop, one row each.

``run_draw`` flies one draw (in process, or over full MAVLink lockstep with its own
simulator process) with the service's guidance and again with the paper's rule as
printed, and returns its row. ``run_campaign`` spreads the draws over a
dask.distributed cluster (a ``LocalCluster`` on this machine, or an existing
scheduler), shows progress, and writes the table (Parquet), the summary plot and the
scenario file of every failing draw, which ``loiter-sitl run`` replays.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TextIO

from bridge.clock import wall_monotonic_s
from bridge.runner import Loop, RunOptions, run_scenario
from bridge.scenario import Scenario, parse_scenario
from bridge.sweep.families import SweepSpec, draw
from transport.faults import FaultSpec

LOSS_ALLOWANCE_M = 0.5
"""A draw loses separation when its truth minimum is under d_s - this."""
SETTLED_STOP_S = 5.0
"""A campaign's in-process flight ends after this long settled (``early``)."""
MERGE_GRACE_S = 15.0
"""A draw whose flight ended before a leaver that had not merged was this long past its
planned merge (a leaver that decided late, after long deferrals, or whose merge runs
late behind a lossy link) is flown again to this long past the latest such merge."""
EXTENSIONS = 3
"""... at most this many times (each flight may bring a later decision of its own)."""


def _late_merge_s(sc: Scenario, res: dict[str, Any]) -> float | None:
    """The latest merge a leaver's last decision planned later than ``MERGE_GRACE_S``
    before the flight's end, for a leaver that has not merged; None if there is none."""
    merged = {e["vehicle"] for e in res["events"] if e["event"] == "merged"}
    last: dict[int, dict[str, Any]] = {}
    for dec in res["decisions"]:
        last[dec["vehicle"]] = dec
    late = [
        float(dec["merge_t_s"])
        for v, dec in last.items()
        if v not in merged and dec.get("merge_t_s") is not None
        and float(dec["merge_t_s"]) + MERGE_GRACE_S > sc.duration_s + 1e-9
    ]  # fmt: skip
    return max(late) if late else None


def _phase_at(events: list[dict[str, Any]], vehicle: int, lane: str, t_s: float) -> str:
    """Where a vehicle was at ``t_s``: loiter, branch (D to F), link (F to Q), main, or
    for a diverted main-lane vehicle incoming (E to I) and then loiter."""
    times = {e["event"]: e["t_s"] for e in events if e["vehicle"] == vehicle}
    if lane == "main":
        if "diverted" in times and t_s >= times["diverted"]:
            if "left_main_lane" not in times or t_s < times["left_main_lane"]:
                return "main"
            if "entered_loiter" not in times or t_s < times["entered_loiter"]:
                return "incoming"
            return "loiter"
        return "main"
    if "left_loiter" not in times or t_s < times["left_loiter"]:
        return "loiter"
    if "entered_transit_link" not in times or t_s < times["entered_transit_link"]:
        return "branch"
    if "merged" not in times or t_s < times["merged"]:
        return "link"
    return "main"


def _fly(
    sc: Scenario,
    mavlink: bool,
    faults: FaultSpec | None = None,
    *,
    early: bool = False,
    stop_under_m: float | None = None,
) -> tuple[dict[str, Any], float, float]:
    """Over UDP (``mavlink``), else in process; a draw with faults needs MAVLink bytes,
    so without ``mavlink`` it flies over loopback transports. ``early`` (in process or
    over UDP): stop once the guidance is settled (``SETTLED_STOP_S``); ``stop_under_m``: at the
    first tick closer than that. Returns the results, the wall time and the scenario
    seconds flown."""
    t0 = wall_monotonic_s()
    loop = Loop.UDP if mavlink else Loop.IN_PROCESS if faults is None else Loop.LOOPBACK
    in_process = loop is Loop.IN_PROCESS
    opts = RunOptions(
        loop=loop,
        quiet=True,
        faults=faults,
        stop_when_settled_s=SETTLED_STOP_S if early and loop is not Loop.LOOPBACK else None,
        stop_under_m=stop_under_m if in_process else None,
    )
    res = run_scenario(sc, opts)
    stopped = res.results["run"].get("stopped")
    flown = sc.duration_s if stopped is None else float(stopped["t_s"])
    results = {k: v for k, v in res.results.items() if k != "run"}
    return results, wall_monotonic_s() - t0, flown


def _check_paper_every(paper_every: int) -> None:
    if paper_every < 1:
        raise ValueError(f"paper_every: expected a whole number of draws >= 1, got {paper_every}")


def run_draw(
    spec: SweepSpec,
    index: int,
    mavlink: bool = False,
    paper: bool = True,
    early: bool = True,
    paper_every: int = 1,
) -> dict[str, Any]:
    """One draw's row (flown twice when ``paper`` and the draw is one of every
    ``paper_every``: as the service decides, and as the paper's rule would; the paper
    fields are None in the others). ``early``: an in-process flight ends once nothing
    is left that could bring two vehicles closer (``FleetGuidance.settled``), and the
    paper rule's flight at its first loss of separation."""
    _check_paper_every(paper_every)
    d = draw(spec, index)
    sc = parse_scenario(d.text, f"{spec.name} draw {index}")
    p = sc.design.params
    d_s = p.safety_distance_m
    row: dict[str, Any] = {
        "sweep": spec.name,
        "seed": spec.seed,
        "draw": index,
        "family": d.family,
        "traffic": d.traffic,
        "leavers": d.leavers,
        "loop": "mavlink" if mavlink else "in-process" if d.faults is None else "loopback",
        "faults": "" if d.faults is None else str(d.faults),
        **{k: v for k, v in d.params.items()},
        "vehicles": len(sc.vehicles),
        "duration_s": sc.duration_s,
    }
    try:
        res, wall, flown = _fly(sc, mavlink, d.faults, early=early)
        for _ in range(EXTENSIONS):
            # The draw's duration comes from its requests; a leaver that decided late
            # (long deferrals) is flown on to its merge, not counted as never merged.
            late = _late_merge_s(sc, res)
            if late is None:
                break
            sc = dataclasses.replace(sc, duration_s=float(math.ceil(late + MERGE_GRACE_S)))
            res, more, flown = _fly(sc, mavlink, d.faults, early=early)
            wall += more
        row["duration_s"] = sc.duration_s
    except Exception as exc:  # a crash is a failing draw, with its reason
        row.update(
            ok=False, lost=True, error=f"{type(exc).__name__}: {exc}", wall_s=0.0, flown_s=0.0
        )
        row.update(_empty_outcome())
        return row
    row["wall_s"] = round(wall, 3)
    row["flown_s"] = round(flown, 2)
    row["error"] = ""
    row.update(_outcome(sc, res, d_s))
    if paper and index % paper_every == 0:
        paper_sc = dataclasses.replace(sc, planner=dataclasses.replace(sc.planner, paper_rule=True))
        try:
            loss_m = d_s - LOSS_ALLOWANCE_M
            pres, _, _ = _fly(paper_sc, False, early=early, stop_under_m=loss_m if early else None)
            ms = pres["min_separation"]
            row["paper_min_separation_m"] = None if ms is None else ms["m"]
            row["paper_lost"] = ms is not None and ms["m"] < loss_m
        except Exception:
            row["paper_min_separation_m"], row["paper_lost"] = None, None
    else:
        row["paper_min_separation_m"], row["paper_lost"] = None, None
    return row


def _empty_outcome() -> dict[str, Any]:
    return {
        "min_separation_m": None,
        "margin_m": None,
        "pair": "",
        "pair_phases": "",
        "min_separation_t_s": None,
        "decisions": 0,
        "kinds": "{}",
        "deferrals": 0,
        "refusals": 0,
        "merged": 0,
        "never_merged": 0,
        "never_merged_reasons": "",
        "merge_error_max_s": None,
        "merge_errors_s": "[]",
        "problems": "",
        "off_plan": 0,
        "diverted": 0,
        "entered_loiter": 0,
        "joined": 0,
        "paper_min_separation_m": None,
        "paper_lost": None,
    }


def _outcome(sc: Scenario, res: dict[str, Any], d_s: float) -> dict[str, Any]:
    lanes = {v.id: v.lane for v in sc.vehicles}
    ms = res["min_separation"]
    events = res["events"]
    kinds = Counter(dec["kind"] for dec in res["decisions"])
    planned = {e["vehicle"]: e.get("planned_t_s") for e in events if e["event"] == "merged"}
    merged_at = {e["vehicle"]: e["t_s"] for e in events if e["event"] == "merged"}
    errors = [
        round(merged_at[v] - t, 3) for v, t in planned.items() if t is not None and v in merged_at
    ]
    requested = [r.vehicle for r in sc.requests]
    never = [v for v in requested if v not in merged_at]
    reasons = []
    for v in never:
        last = [dec for dec in res["decisions"] if dec["vehicle"] == v]
        merge_t = last[-1].get("merge_t_s") if last else None
        if merge_t is not None and merge_t > sc.duration_s:
            dec = last[-1]
            reasons.append(
                f"{v}: left at {dec['t_s']:g} s ({dec['kind']}), merge planned at "
                f"{merge_t:g} s, after the run's end at {sc.duration_s:g} s"
            )
        else:
            reasons.append(f"{v}: {last[-1]['reason'] if last else 'no decision'}")
    out = {
        "ok": bool(res["ok"]),
        "min_separation_m": None if ms is None else ms["m"],
        "margin_m": None if ms is None else round(ms["m"] - d_s, 3),
        "lost": ms is not None and ms["m"] < d_s - LOSS_ALLOWANCE_M,
        "pair": "" if ms is None else f"{ms['pair'][0]}-{ms['pair'][1]}",
        "pair_phases": ""
        if ms is None
        else "/".join(
            sorted(_phase_at(events, v, lanes.get(v, "main"), ms["t_s"]) for v in ms["pair"])
        ),
        "min_separation_t_s": None if ms is None else ms["t_s"],
        "decisions": sum(kinds.values()),
        "kinds": json.dumps(dict(sorted(kinds.items()))),
        "deferrals": kinds.get("defer", 0),
        "refusals": len(res["refusals"]),
        "merged": len(merged_at),
        "never_merged": len(never),
        "never_merged_reasons": "; ".join(reasons),
        "merge_error_max_s": max((abs(e) for e in errors), default=None),
        "merge_errors_s": json.dumps(errors),
        "problems": "; ".join(res["problems"]),
        "off_plan": sum(1 for e in events if e["event"] == "off_plan"),
        "diverted": sum(1 for e in events if e["event"] == "diverted"),
        "entered_loiter": sum(1 for e in events if e["event"] == "entered_loiter"),
        "joined": sum(1 for e in events if e["event"] == "joined"),
    }
    return out


def failed(row: dict[str, Any]) -> bool:
    """A draw to look at: separation lost, a refusal, or a crash."""
    return bool(row["lost"] or row["refusals"] or row["error"])


# -- the campaign ------------------------------------------------------------------------
@dataclass
class Progress:
    total: int
    out: TextIO = field(default_factory=lambda: sys.stderr)
    done: int = 0
    failures: int = 0
    started_s: float = 0.0
    resumed: int = 0
    """Draws done before this run (a resumed campaign): not counted in the rate."""

    def update(self, row: dict[str, Any]) -> None:
        self.done += 1
        self.failures += int(failed(row))
        elapsed = max(wall_monotonic_s() - self.started_s, 1e-9)
        rate = (self.done - self.resumed) / elapsed
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        width = 30
        filled = int(width * self.done / max(self.total, 1))
        bar = "#" * filled + "." * (width - filled)
        self.out.write(
            f"\r[{bar}] {self.done}/{self.total} draws, {self.failures} failing, "
            f"{rate:.2f} draws/s, {left:.0f} s left "
        )
        self.out.flush()

    def close(self) -> None:
        self.out.write("\n")
        self.out.flush()


ROWS_FILE = "rows.jsonl"
"""Each finished draw's row, appended and flushed as it comes (after a header line that
names the campaign): what ``--resume`` continues from, and nothing is lost on Ctrl-C."""


class CampaignError(ValueError):
    """A campaign that cannot start as asked (names the file and what differs)."""


CODE_PACKAGES = ("bridge", "sim", "units", "transport", "mavcodec", "inputs")
"""The packages whose sources fly a draw and write its row."""


def code_fingerprint() -> str:
    """A digest of every Python source of ``CODE_PACKAGES`` (names and contents): rows
    flown by other code are not the same campaign."""
    root = Path(__file__).resolve().parents[2]
    digest = hashlib.sha256()
    for package in CODE_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode() + b"\0")
            digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:16]


def _header(
    spec: SweepSpec, mavlink: bool, paper: bool, early: bool, paper_every: int, first: int = 0
) -> dict[str, Any]:
    fingerprint = hashlib.sha256(repr(dataclasses.replace(spec, path=None)).encode()).hexdigest()
    return {
        "campaign": spec.name,
        "seed": spec.seed,
        "spec_sha256": fingerprint[:16],
        "code_sha256": code_fingerprint(),
        "loop": "mavlink" if mavlink else "in-process",
        "paper": paper,
        "paper_every": paper_every if paper else None,
        "early": early,
        "first": first,
    }


SLICE_KEY = "first"
"""The one header key in which slices of one campaign differ."""


def read_rows(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A campaign's ``rows.jsonl``: its header and rows (a last line cut short by a
    kill is dropped)."""
    try:
        lines = path.read_text().splitlines()
    except OSError as exc:
        raise CampaignError(f"{path}: cannot read the campaign's rows ({exc.strerror})") from exc
    try:
        header = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        header = None
    if not isinstance(header, dict) or "campaign" not in header:
        raise CampaignError(f"{path}: line 1: not a campaign header")
    rows = []
    for line in lines[1:]:
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return header, rows


def merge_slices(paths: list[Path]) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The rows of one campaign flown in slices (``run_campaign(first=...)``, on other
    machines or other days): every file must name the same campaign, flown the same
    way by the same code, and no draw may be in two. Returns the first file's header
    (without ``first``) and the rows in draw order."""
    if not paths:
        raise CampaignError("no campaign rows to merge")
    merged: dict[str, Any] | None = None
    where: dict[int, Path] = {}
    rows: list[dict[str, Any]] = []
    for path in paths:
        header, these = read_rows(path)
        header = {k: v for k, v in header.items() if k != SLICE_KEY}
        if merged is None:
            merged = header
        elif header != merged:
            diff = _header_diff(header, merged, f"in {paths[0]}")
            raise CampaignError(f"{path}: another campaign ({diff})")
        for row in these:
            k = int(row["draw"])
            if k in where:
                raise CampaignError(f"{path}: draw {k} is in {where[k]} too")
            where[k] = path
            rows.append(row)
    assert merged is not None
    rows.sort(key=lambda r: r["draw"])
    return merged, rows


def draw_ranges(draws: list[int]) -> list[tuple[int, int]]:
    """Sorted draw numbers as inclusive runs: [0, 1, 2, 5] -> [(0, 2), (5, 5)]."""
    out: list[tuple[int, int]] = []
    for k in sorted(draws):
        if out and k == out[-1][1] + 1:
            out[-1] = (out[-1][0], k)
        else:
            out.append((k, k))
    return out


def _header_diff(there: dict[str, Any], here: dict[str, Any], here_is: str) -> str:
    """What differs between two campaign headers, key by key, for an error message."""
    return ", ".join(
        f"{k} {there.get(k)!r} there, {v!r} {here_is}" for k, v in here.items() if there.get(k) != v
    )


def _earlier_rows(path: Path, header: dict[str, Any]) -> list[dict[str, Any]]:
    """The rows a resumed campaign keeps (those of the same campaign, flown the same
    way); none if there is no file yet (or an empty one), and a last line cut short
    by a kill is dropped."""
    if not path.exists() or path.stat().st_size == 0:
        return []
    first, rows = read_rows(path)
    if first != header:
        raise CampaignError(
            f"{path}: another campaign ({_header_diff(first, header, 'now')}): --resume "
            f"needs the same spec, loop, options and code (code_sha256: the sources of "
            f"{', '.join(CODE_PACKAGES)}), or use another --out"
        )
    return rows


def run_campaign(
    spec: SweepSpec,
    out_dir: Path,
    *,
    draws: int | None = None,
    mavlink: bool = False,
    paper: bool = True,
    early: bool = True,
    paper_every: int = 1,
    resume: bool = False,
    first: int = 0,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: TextIO | Literal["stderr"] | None = "stderr",
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Every draw on dask.distributed; writes ``rows.jsonl`` as draws finish, then
    ``results.parquet``, ``summary.png`` and ``failures/draw-K.yaml`` under
    ``out_dir`` (the table and plot also when interrupted); returns the rows in draw
    order. ``resume``: keep the rows already in ``rows.jsonl`` and fly the rest.
    ``paper_every``: the paper rule's comparison flight on one draw in that many (its
    loss rate is then that sample's). ``first``: fly draws ``first`` to ``draws - 1``
    only, a slice of the campaign (``merge_slices`` puts slices back together)."""
    import importlib

    dist: Any = importlib.import_module("dask.distributed")  # untyped: used as Any

    n = spec.draws if draws is None else draws
    if not 0 <= first < n:
        raise CampaignError(
            f"first draw {first}: expected a whole number from 0 to {n - 1} (the campaign "
            f"has {n} draws)"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    fail_dir = out_dir / "failures"
    _check_paper_every(paper_every)
    header = _header(spec, mavlink, paper, early, paper_every, first)
    rows_path = out_dir / ROWS_FILE
    rows: list[dict[str, Any]] = []
    if resume:
        rows = [r for r in _earlier_rows(rows_path, header) if first <= r["draw"] < n]
    done = {r["draw"] for r in rows}
    todo = [k for k in range(first, n) if k not in done]
    rows_file = rows_path.open("w")
    rows_file.write(json.dumps(header) + "\n")
    for row in rows:
        rows_file.write(json.dumps(row) + "\n")
    rows_file.flush()
    out = sys.stderr if progress == "stderr" else progress  # the stream of the moment
    bar = Progress(n - first, out) if out is not None else None
    if bar is not None:
        bar.done = len(rows)
        bar.failures = sum(failed(r) for r in rows)
        bar.resumed = len(rows)
        bar.started_s = wall_monotonic_s()
    cluster = client = None
    try:
        if todo:
            if scheduler is None:
                cluster = dist.LocalCluster(
                    n_workers=workers or 2,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=None,
                    silence_logs=40,
                )
                client = dist.Client(cluster)
            else:
                client = dist.Client(scheduler)
            futures = [
                client.submit(run_draw, spec, k, mavlink, paper, early, paper_every, pure=False)
                for k in todo
            ]
            for fut in dist.as_completed(futures):
                row = fut.result()
                rows.append(row)
                rows_file.write(json.dumps(row) + "\n")
                rows_file.flush()
                if failed(row):
                    fail_dir.mkdir(exist_ok=True)
                    why = row["error"] or row["problems"] or f"{row['refusals']} refusals"
                    text = draw(spec, row["draw"]).text
                    (fail_dir / f"draw-{row['draw']}.yaml").write_text(f"# failed: {why}\n{text}")
                if bar is not None:
                    bar.update(row)
                if on_row is not None:
                    on_row(row)
    finally:
        rows_file.close()
        if bar is not None:
            bar.close()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        rows.sort(key=lambda r: r["draw"])
        if rows:
            write_table(rows, out_dir / "results.parquet")
            write_summary_plot(rows, out_dir / "summary.png")
    return rows


def write_table(rows: list[dict[str, Any]], path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.Table.from_pylist(rows), path)


def summarize(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The campaign's figures: losses, refusals, decision kinds, merge-time error,
    deferral rate, the paper rule's loss rate."""
    import numpy as np

    errors = [abs(e) for r in rows for e in json.loads(r["merge_errors_s"])]
    kinds: Counter[str] = Counter()
    for r in rows:
        kinds.update(json.loads(r["kinds"]))
    decisions = sum(kinds.values())
    paper = [r["paper_lost"] for r in rows if r["paper_lost"] is not None]
    return {
        "draws": len(rows),
        "lost": sum(bool(r["lost"]) for r in rows),
        "refusals": sum(int(r["refusals"]) for r in rows),
        "errors": sum(bool(r["error"]) for r in rows),
        "never_merged": sum(int(r["never_merged"]) for r in rows),
        "kinds": dict(sorted(kinds.items())),
        "deferral_rate": round(kinds.get("defer", 0) / decisions, 4) if decisions else None,
        "merge_error_median_s": round(float(np.median(errors)), 3) if errors else None,
        "merge_error_p99_s": round(float(np.percentile(errors, 99)), 3) if errors else None,
        "min_margin_m": min(
            (r["margin_m"] for r in rows if r["margin_m"] is not None), default=None
        ),
        "paper_lost": sum(bool(x) for x in paper),
        "paper_draws": len(paper),
    }


def write_summary_plot(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(2, 2, figsize=(11, 8))
    ds = np.array([r["safety_distance_m"] for r in rows if r["min_separation_m"] is not None])
    ms = np.array([r["min_separation_m"] for r in rows if r["min_separation_m"] is not None])
    pm = np.array(
        [r["paper_min_separation_m"] if r["paper_min_separation_m"] is not None else np.nan
         for r in rows if r["min_separation_m"] is not None]
    )  # fmt: skip
    a = ax[0, 0]
    if ds.size:
        a.scatter(ds, pm - ds, s=8, c="tab:red", alpha=0.5, label="paper's rule")
        a.scatter(ds, ms - ds, s=8, c="tab:blue", label="this service")
    a.axhline(0.0, color="k", lw=0.8)
    a.axhline(-LOSS_ALLOWANCE_M, color="k", lw=0.8, ls="--", label=f"d_s - {LOSS_ALLOWANCE_M} m")
    a.set_xlabel("d_s (m)")
    a.set_ylabel("truth minimum separation - d_s (m)")
    a.set_title("minimum separation")
    a.legend(fontsize=8)
    kinds: Counter[str] = Counter()
    for r in rows:
        kinds.update(json.loads(r["kinds"]))
    a = ax[0, 1]
    names = sorted(kinds)
    a.bar(names, [kinds[k] for k in names], color="tab:gray")
    a.set_title("decisions by kind")
    errors = [e for r in rows for e in json.loads(r["merge_errors_s"])]
    a = ax[1, 0]
    if errors:
        a.hist(errors, bins=40, color="tab:green")
    a.set_xlabel("merge time - planned (s)")
    a.set_title("merge-time error")
    fams = sorted({r["family"] for r in rows})
    rates = []
    for f in fams:
        dec = sum(r["decisions"] for r in rows if r["family"] == f)
        dfr = sum(r["deferrals"] for r in rows if r["family"] == f)
        rates.append(dfr / dec if dec else 0.0)
    a = ax[1, 1]
    a.bar(fams, rates, color="tab:orange")
    a.set_ylim(0, 1)
    a.set_title("deferral rate (deferrals / decisions) by family")
    a.tick_params(axis="x", labelrotation=20)
    s = summarize(rows)
    fig.suptitle(
        f"{len(rows)} draws: {s['lost']} lost separation, {s['refusals']} refusals; "
        f"paper's rule lost {s['paper_lost']} of {s['paper_draws']}"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


__all__ = [
    "LOSS_ALLOWANCE_M",
    "failed",
    "run_campaign",
    "run_draw",
    "summarize",
    "write_summary_plot",
    "write_table",
]
