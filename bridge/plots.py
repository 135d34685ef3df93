"""Plots of a run, from the simulator's truth log (matplotlib, files only).

Trajectory snapshots like the paper's Figures 4 and 6 (lanes, loiter slots, the
insertion patch, labelled vehicles) at t = 0, the decision, the transit-link entry,
the merge and the end; analysis plots like its Figures 5 and 7 (the outgoing UAV's
speed, lateral acceleration and flight-path angle, and the gaps between consecutive
main-lane UAVs against time with d_s).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from bridge.corridor.lanes import Lane
from bridge.report import truth_arrays

if TYPE_CHECKING:
    from bridge.runner import RunResult
    from bridge.station import Report


def _corridor_xy(res: RunResult) -> tuple[np.ndarray, list[int], np.ndarray, np.ndarray]:

    t, ids, east, north = truth_arrays(res.header, res.truth)
    b = math.radians(res.scenario.anchor.bearing_deg)
    x = east * math.sin(b) + north * math.cos(b)
    y = -east * math.cos(b) + north * math.sin(b)
    return t, ids, x, y


def _external_tracks(report: Report) -> dict[int, np.ndarray]:
    """The service's estimates of external vehicles: id -> (K, 4) of t, x, y, speed."""
    out: dict[int, list[tuple[float, float, float, float]]] = {}
    for t, vid, x, y, v in report.history:
        out.setdefault(vid, []).append((t, x, y, v))
    return {vid: np.array(rows) for vid, rows in out.items()}


def _draw_lanes(ax: Any, res: RunResult, x_lo: float, x_hi: float) -> None:
    c = res.scenario.corridor
    for lane, seg in c.segments.items():
        s = np.linspace(x_lo, x_hi, 2) if lane is Lane.MAIN else np.linspace(0, seg.length_m, 200)
        pts = seg.points(s)
        ax.plot(pts[:, 0], pts[:, 1], color="0.55", lw=1.0, zorder=1)
    for name in ("D", "F", "Q", "E", "C", "I"):
        px, py = getattr(c, name)
        ax.annotate(
            name, (px, py), textcoords="offset points", xytext=(4, -10), fontsize=8, color="0.35"
        )


def _snapshot(
    ax: Any,
    res: RunResult,
    k: int,
    t: np.ndarray,
    ids: list[int],
    x: np.ndarray,
    y: np.ndarray,
    title: str,
    when: float,
    external: dict[int, np.ndarray],
) -> None:
    sc = res.scenario
    c = sc.corridor
    d = sc.design
    x_lo = float(min(x.min() if x.size else 0.0, -300.0)) - 50.0
    x_hi = float(max(x.max() if x.size else 0.0, 400.0)) + 50.0
    _draw_lanes(ax, res, x_lo, x_hi)
    tk = float(t[k])
    for slot in range(d.params.slots):
        sx, sy = sc.slots.position(slot, tk)
        ax.plot(sx, sy, marker="o", ms=9, mfc="none", mec="tab:green", zorder=2)
    decisions = [dd for dd in res.results["decisions"] if dd["kind"] != "defer"]
    for dd in decisions:
        if dd["t_s"] - 1e-6 <= tk <= dd["t_s"] + dd["t_out_s"] + 1e-6 or tk == 0.0:
            shift = d.params.main_lane_speed_m_s * (tk - dd["t_s"])
            lo = c.Q[0] - d.patch_max_m + shift
            hi = c.Q[0] - d.patch_min_m + shift
            ax.axvspan(lo, hi, ymin=0, ymax=1, color="tab:green", alpha=0.12, lw=0, zorder=0)
            ins = c.Q[0] - dd["insert_at_m"] + shift
            ax.plot([ins], [c.main_lane_y_m], marker="|", ms=14, color="tab:green")
            break
    outgoing = {dd["vehicle"] for dd in decisions}
    for j, vid in enumerate(ids):
        color = "black" if vid in outgoing else "tab:blue"
        ax.plot(x[: k + 1, j], y[: k + 1, j], color=color, lw=0.6, alpha=0.35, zorder=2)
        ax.plot(
            x[k, j], y[k, j], marker="^" if vid in outgoing else "o", color=color, ms=6, zorder=3
        )
        ax.annotate(
            str(vid),
            (x[k, j], y[k, j]),
            textcoords="offset points",
            xytext=(3, 5),
            fontsize=8,
            color=color,
        )
    for vid, tr in external.items():
        past = tr[tr[:, 0] <= when + 1e-9]
        if past.size == 0:
            continue
        color = "black" if vid in outgoing else "tab:purple"
        ax.plot(past[:, 1], past[:, 2], color=color, lw=0.6, alpha=0.35, ls="--", zorder=2)
        ax.plot(
            past[-1, 1],
            past[-1, 2],
            marker="^" if vid in outgoing else "s",
            color=color,
            ms=6,
            zorder=3,
        )
        ax.annotate(
            f"{vid} (ext.)",
            (past[-1, 1], past[-1, 2]),
            textcoords="offset points",
            xytext=(3, 5),
            fontsize=8,
            color=color,
        )
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    ax.set_xlim(x_lo, x_hi)
    low = -d.loiter_radius_m - 60.0
    for tr in external.values():
        low = min(low, float(tr[:, 2].min()) - 40.0)
    ax.set_ylim(low, c.main_lane_y_m + 80.0)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def write_plots(res: RunResult, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    t, ids, x, y = _corridor_xy(res)
    external = _external_tracks(res.report)
    if t.size == 0 and external:
        t = np.unique(np.concatenate([tr[:, 0] for tr in external.values()]))
        x = np.zeros((t.size, 0))
        y = np.zeros((t.size, 0))
    moments: list[tuple[str, float]] = [("t = 0", 0.0)]
    for ev in res.results["events"]:
        if ev["event"] == "left_loiter":
            moments.append((f"decision, UAV {ev['vehicle']} leaves the loiter", ev["t_s"]))
        elif ev["event"] == "entered_transit_link":
            moments.append((f"UAV {ev['vehicle']} enters the transit link", ev["t_s"]))
        elif ev["event"] == "merged":
            moments.append((f"UAV {ev['vehicle']} merges", ev["t_s"]))
    moments.append(("end", float(t[-1])))
    written: list[Path] = []
    fig, axes = plt.subplots(len(moments), 1, figsize=(11, 3.1 * len(moments)))
    for ax, (label, when) in zip(np.atleast_1d(axes), moments, strict=True):
        k = int(np.clip(np.searchsorted(t, when), 0, t.size - 1))
        _snapshot(ax, res, k, t, ids, x, y, f"{label} (t = {t[k]:.2f} s)", float(t[k]), external)
    fig.suptitle(f"{res.scenario.name}: trajectories", fontsize=12)
    fig.tight_layout()
    path = out_dir / "trajectories.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)

    n = max(len(ids), 1)
    rows = res.truth[: (res.truth.size // n) * n].reshape(-1, n)
    outgoing = [dd["vehicle"] for dd in res.results["decisions"] if dd["kind"] != "defer"]
    d_s = res.scenario.design.params.safety_distance_m
    fig, axes = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    for vid in dict.fromkeys(outgoing):
        if vid in ids:
            j = ids.index(vid)
            tt, xs, ys = t, x[:, j], y[:, j]
            speed, lat = rows["speed_m_s"][:, j], rows["lat_accel_m_s2"][:, j]
        elif vid in external and len(external[vid]) > 2:
            tr = external[vid]  # no truth: the service's estimate
            tt, xs, ys, speed = tr[:, 0], tr[:, 1], tr[:, 2], tr[:, 3]
            heading = np.unwrap(np.arctan2(np.gradient(ys), np.gradient(xs)))
            lat = speed * np.gradient(heading, tt)
        else:
            continue
        axes[0].plot(tt, speed, label=f"UAV {vid}")
        axes[1].plot(tt, lat, label=f"UAV {vid}")
        # The course angle as the paper's flight-path angle: wrapped to (-180, 180].
        course = np.degrees(np.arctan2(np.gradient(ys), np.gradient(xs)))
        jumps = np.abs(np.diff(course, prepend=course[:1])) > 180.0
        axes[2].plot(tt, np.where(jumps, np.nan, course), label=f"UAV {vid}")
    p = res.scenario.design.params
    axes[0].axhline(p.speed_min_m_s, color="0.6", ls=":", lw=0.8)
    axes[0].axhline(p.speed_max_m_s, color="0.6", ls=":", lw=0.8)
    axes[0].set_ylabel("speed (m/s)")
    axes[1].set_ylabel("lateral accel. (m/s^2)")
    axes[2].set_ylabel("flight-path angle (deg)")
    axes[2].set_ylim(-185, 185)
    # External vehicles (no truth) by the service's estimates, on the same time grid.
    gx, gy, gids = x, y, list(ids)
    for vid, tr in external.items():
        if vid in ids or len(tr) < 2:
            continue
        inside = (t >= tr[0, 0]) & (t <= tr[-1, 0])
        ex = np.where(inside, np.interp(t, tr[:, 0], tr[:, 1]), np.nan)
        ey = np.where(inside, np.interp(t, tr[:, 0], tr[:, 2]), np.nan)
        gx, gy, gids = np.column_stack([gx, ex]), np.column_stack([gy, ey]), [*gids, vid]
    with np.errstate(invalid="ignore"):
        on_main = np.abs(gy - res.scenario.corridor.main_lane_y_m) < 5.0
    gaps: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for k in range(0, t.size, 5):
        members = [j for j in range(len(gids)) if on_main[k, j]]
        members.sort(key=lambda j: -gx[k, j])
        for a, b in itertools.pairwise(members):
            gap = float(gx[k, a] - gx[k, b])
            gaps.setdefault((gids[a], gids[b]), []).append((float(t[k]), gap))
    for (a, b), series in gaps.items():
        arr = np.array(series)
        axes[3].plot(arr[:, 0], arr[:, 1], lw=1.0, label=f"{a}-{b}")
    axes[3].axhline(d_s, color="tab:red", ls="--", lw=1.0, label="d_s")
    axes[3].set_ylabel("gap ahead on the main lane (m)")
    axes[3].set_xlabel("t (s)")
    axes[3].legend(fontsize=7, ncol=6, loc="upper right")
    for ax in axes[:3]:
        if outgoing:
            ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    axes[3].grid(alpha=0.3)
    fig.suptitle(f"{res.scenario.name}: outgoing UAV and main-lane gaps", fontsize=12)
    fig.tight_layout()
    path = out_dir / "analysis.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    written.append(path)
    return written
