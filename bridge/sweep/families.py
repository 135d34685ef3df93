"""Traffic families for Monte Carlo campaigns, and seeded draws of scenarios from them.

A sweep spec (YAML) names families of random scenarios and how many draws to make:

    name: dense-traffic
    seed: 7
    draws: 200
    families:
      - name: two-leavers-dense
        weight: 1                  # share of the draws
        slots: [4, 10]             # integers: inclusive range
        safety_distance_m: [30, 80]
        speed_min_m_s: [12, 20]
        speed_span_m_s: [12, 22]   # V_max - V_min
        main_speed_at: [0.3, 0.7]  # where V_m sits between V_min and V_max
        transit_link_radius_m: [40, 90]
        patch_length_m: [300, 700]
        traffic: [dense, packed, gap]  # spacing modes, one drawn per draw
        leavers: [2, 2]
        leaver_spacing_s: [0, 6]   # between one leaver's request and the next
        diverters: [0, 2]          # main-lane UAVs diverted into free slots (default 0)
        joiners: [0, 2]            # vehicles joining free slots from off the lanes (default 0)
        off_speed_share: 0.2       # main-lane UAVs starting off V_m ...
        off_speed_m_s: 1.5         # ... by up to this much
        reaction_s: 0              # the station's first command may take this long
        airframe: sim              # or arduplane: the calibrated ArduPlane airframe

Every number is drawn off any grid (three decimals or more); origins and main-lane
bearings are drawn anywhere. Draw ``k`` of a spec uses the generator seeded with
``(seed, k)``, so any draw can be made again alone. A draw that gives an impossible
corridor (Proposition 2's d_L not positive, lanes that need more bank than is flown)
is drawn again from the next sub-seed.

A main-lane UAV that starts faster than the one ahead is never put where no station
could save the pair: closing at c with a gap g, it needs g - d_s + 0.25 m >= c tau +
c^2 / (2 a) (tau the family's ``reaction_s``, a = 3 m/s2, the simulator's speed-change
rate, or what a calibrated airframe's draws plan), and is slowed to the fastest start
that meets it. tau also counts the time the leader takes to slow to V_m at that rate
(it is told V_m too, and the pair closes as at the start meanwhile). Behind a leader
that the spacing guard slows under V_m for the UAV ahead of it (a train), the follower
starts no faster than braking to its leader's speeds, then following them, can save
(``bridge.sweep.trains`` works each UAV's speeds out front to back). A family on a
calibrated airframe (``airframe: arduplane``) keeps V_max under the airframe's top speed
and plans its speed-change rate (``AIRFRAME_PLANS``).
A link that loses frames (the faults families) earns its reaction time: the station may
hear of a vehicle, or reach it, only after a few lost frames.

A joiner (``joiners``) starts off every lane (the scenario's ``start``): anywhere
``JOIN_START_M`` outside the loiter circle by d_s + 20 m to 400 m, at a random heading
and speed, at least d_s + ``JOIN_CLEAR_M`` from the main lane and from every other
joiner (so further than a vehicle turning away at its bank limit needs), and joins a
free slot (``slot: auto``; the slots' random fill leaves room for them); half of them
are then reinserted, a random time within a lap after their join. Its draws fly
``JOIN_EXTRA_S`` longer (the joins).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from bridge.corridor import Corridor, CorridorParams, design_corridor
from bridge.corridor.design import DesignError
from bridge.scenario import AIRFRAMES, ScenarioError, parse_scenario
from bridge.sweep import trains
from inputs import InputFileError, load, read_text
from transport.faults import FaultSpec, FaultSpecError, parse_faults

TRAFFIC_MODES = ("sparse", "dense", "packed", "gap")
"""Main-lane spacing: 1.6-3 d_s; d_s + 0.5 m to 1.6 d_s; d_s + 0.5 to 4 m; dense with
one gap of 3-6 d_s."""

RANGE_KEYS = (
    "slots",
    "safety_distance_m",
    "speed_min_m_s",
    "speed_span_m_s",
    "main_speed_at",
    "transit_link_radius_m",
    "patch_length_m",
    "leavers",
    "leaver_spacing_s",
    "diverters",
    "joiners",
)
DEFAULTS: dict[str, Any] = {
    "weight": 1.0,
    "slots": [4, 10],
    "safety_distance_m": [30.0, 80.0],
    "speed_min_m_s": [12.0, 20.0],
    "speed_span_m_s": [12.0, 22.0],
    "main_speed_at": [0.3, 0.7],
    "transit_link_radius_m": [40.0, 90.0],
    "patch_length_m": [300.0, 700.0],
    "traffic": list(TRAFFIC_MODES),
    "leavers": [1, 1],
    "leaver_spacing_s": [0.0, 6.0],
    "diverters": [0, 0],
    "joiners": [0, 0],
    "off_speed_share": 0.2,
    "off_speed_m_s": 1.5,
    "reaction_s": 0.0,
    "ahead_m": 400.0,
    "behind_m": 500.0,
}


class SweepSpecError(ValueError):
    """A sweep spec that cannot be used: names the file and the key."""


@dataclass(frozen=True)
class Family:
    name: str
    weight: float
    ranges: dict[str, tuple[float, float]]
    traffic: tuple[str, ...]
    off_speed_share: float
    off_speed_m_s: float
    ahead_m: float
    behind_m: float
    reaction_s: float = 0.0
    """The time a first command may take to reach a vehicle (see the module's note)."""
    faults: FaultSpec | None = None
    """A fault layer every draw of the family flies through (its seed: the draw's)."""
    airframe: str = "sim"
    """The simulated vehicles' airframe (``bridge.scenario.AIRFRAMES``). A calibrated
    one's draws keep V_max under its top speed and plan its speed-change rate
    (``AIRFRAME_PLANS``)."""


AIRFRAME_PLANS: dict[str, tuple[float, float, float]] = {"arduplane": (0.6, 0.48, 32.0)}
"""For a family's calibrated airframe: the planner's ``accel_m_s2`` and
``approach_accel_m_s2`` its draws say (the airframe's 0.6 m/s2, and 0.8 of it, as the
simulator's airframe is planned: 3 and 2.4) and the highest V_max they draw (under its
32.7 m/s top speed)."""


@dataclass(frozen=True)
class SweepSpec:
    name: str
    seed: int
    draws: int
    families: tuple[Family, ...]
    path: Path | None = None


def _range(file: str, where: str, value: Any, integer: bool) -> tuple[float, float]:
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(v) for v in value)
        or value[0] > value[1]
    ):
        raise SweepSpecError(f"{file}: {where}: expected [low, high] numbers, got {value!r}")
    if integer and not all(float(v).is_integer() for v in value):
        raise SweepSpecError(f"{file}: {where}: expected whole numbers, got {value!r}")
    return float(value[0]), float(value[1])


def parse_sweep(text: str, file: str = "<sweep>", path: Path | None = None) -> SweepSpec:
    try:
        doc = load(text, file)
    except InputFileError as exc:
        raise SweepSpecError(str(exc)) from None
    if not isinstance(doc, dict):
        raise SweepSpecError(f"{file}: expected a mapping with name, seed, draws, families")
    unknown = set(doc) - {"name", "seed", "draws", "families"}
    if unknown:
        raise SweepSpecError(f"{file}: unknown key(s) {sorted(unknown)}")
    name = doc.get("name")
    if not isinstance(name, str) or not name:
        raise SweepSpecError(f"{file}: name: expected a non-empty string")
    seed, draws = doc.get("seed", 0), doc.get("draws")
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise SweepSpecError(f"{file}: seed: expected a whole number >= 0, got {seed!r}")
    if not isinstance(draws, int) or isinstance(draws, bool) or not 1 <= draws <= 10_000_000:
        raise SweepSpecError(f"{file}: draws: expected a whole number >= 1, got {draws!r}")
    fams = doc.get("families")
    if not isinstance(fams, list) or not fams:
        raise SweepSpecError(f"{file}: families: expected a non-empty list")
    out: list[Family] = []
    for k, f in enumerate(fams):
        where = f"families[{k}]"
        if not isinstance(f, dict) or not isinstance(f.get("name"), str):
            raise SweepSpecError(f"{file}: {where}: expected a mapping with a name")
        bad = set(f) - set(DEFAULTS) - {"name", "faults", "airframe"}
        if bad:
            raise SweepSpecError(f"{file}: {where}: unknown key(s) {sorted(bad)}")
        merged = {**DEFAULTS, **f}
        ranges = {
            key: _range(
                file,
                f"{where}.{key}",
                merged[key],
                key in ("slots", "leavers", "diverters", "joiners"),
            )
            for key in RANGE_KEYS
        }
        traffic = merged["traffic"]
        if not isinstance(traffic, list) or not traffic or not set(traffic) <= set(TRAFFIC_MODES):
            raise SweepSpecError(
                f"{file}: {where}.traffic: expected a list of {', '.join(TRAFFIC_MODES)}"
            )
        nums = {}
        for key in (
            "weight",
            "off_speed_share",
            "off_speed_m_s",
            "reaction_s",
            "ahead_m",
            "behind_m",
        ):
            v = merged[key]
            if not isinstance(v, int | float) or isinstance(v, bool) or not 0 <= v < math.inf:
                raise SweepSpecError(f"{file}: {where}.{key}: expected a number >= 0")
            nums[key] = float(v)
        if ranges["slots"][0] < 3 or ranges["leavers"][0] < 1:
            raise SweepSpecError(f"{file}: {where}: needs slots >= 3 and leavers >= 1")
        if ranges["leavers"][1] > ranges["slots"][0]:
            raise SweepSpecError(f"{file}: {where}.leavers: more leavers than slots")
        if ranges["leavers"][1] + ranges["joiners"][1] > ranges["slots"][0]:
            raise SweepSpecError(f"{file}: {where}.joiners: more leavers and joiners than slots")
        out.append(
            Family(
                f["name"],
                nums["weight"],
                ranges,
                tuple(traffic),
                nums["off_speed_share"],
                nums["off_speed_m_s"],
                nums["ahead_m"],
                nums["behind_m"],
                nums["reaction_s"],
                _faults(file, f"{where}.faults", f.get("faults")),
                _airframe(file, f"{where}.airframe", f.get("airframe", "sim")),
            )
        )
    if sum(f.weight for f in out) <= 0:
        raise SweepSpecError(f"{file}: families: the weights sum to 0")
    return SweepSpec(name, seed, draws, tuple(out), path)


RECOVERY_ACCEL_M_S2 = 3.0
RECOVERY_MARGIN_M = 0.25
JOIN_START_M = (20.0, 400.0)
"""A joiner starts this far outside the loiter circle, over d_s (the near end: clear of
every slot)."""
JOIN_CLEAR_M = 200.0
"""... and at least d_s + this from the main lane and from every other joiner."""
JOIN_EXTRA_S = 120.0
"""A draw with joiners flies this much longer."""


def _recoverable_closing(
    excess_m: float, reaction_s: float, a: float = RECOVERY_ACCEL_M_S2
) -> float:
    """The fastest closing speed at which a pair ``excess_m`` over d_s can still be
    stopped closing within ``RECOVERY_MARGIN_M`` under d_s, the follower acting
    ``reaction_s`` late and then braking at ``a`` (the simulator's airframe:
    ``RECOVERY_ACCEL_M_S2``; a calibrated one: what its draws plan)."""
    budget = excess_m + RECOVERY_MARGIN_M
    if budget <= 0.0:
        return 0.0
    return a * (-reaction_s + math.sqrt(reaction_s * reaction_s + 2.0 * budget / a))


def _airframe(file: str, where: str, value: Any) -> str:
    if not isinstance(value, str) or value not in AIRFRAMES:
        raise SweepSpecError(f"{file}: {where}: expected one of {', '.join(AIRFRAMES)}")
    return value


def _faults(file: str, where: str, value: Any) -> FaultSpec | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise SweepSpecError(f"{file}: {where}: expected a fault spec such as 'loss=0.3'")
    try:
        spec = parse_faults(value)
    except FaultSpecError as exc:
        raise SweepSpecError(f"{file}: {where}: {exc}") from None
    if "seed=" in value:
        raise SweepSpecError(f"{file}: {where}: no seed here: each draw's is its own")
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    p = Path(path)
    try:
        text = read_text(p)
    except InputFileError as exc:
        raise SweepSpecError(str(exc)) from None
    return parse_sweep(text, str(p), p)


@dataclass(frozen=True)
class Draw:
    """One scenario of a sweep: its YAML text and what it was drawn with."""

    index: int
    family: str
    traffic: str
    leavers: int
    text: str
    params: dict[str, float]
    faults: FaultSpec | None = None
    """The family's fault layer with this draw's seed."""


def _u(rng: np.random.Generator, lo_hi: tuple[float, float], nd: int = 3) -> float:
    return round(float(rng.uniform(*lo_hi)), nd)


def _i(rng: np.random.Generator, lo_hi: tuple[float, float]) -> int:
    return int(rng.integers(int(lo_hi[0]), int(lo_hi[1]) + 1))


def draw(spec: SweepSpec, index: int) -> Draw:
    """Draw ``index`` of ``spec`` (the same every time)."""
    for attempt in range(1000):
        rng = np.random.default_rng([spec.seed, index, attempt])
        weights = np.array([f.weight for f in spec.families])
        fam = spec.families[int(rng.choice(len(weights), p=weights / weights.sum()))]
        made = _try(rng, spec, fam, index)
        if made is None:
            continue
        try:
            parse_scenario(made.text, f"{spec.name} draw {index}")
        except ScenarioError:
            continue  # a corridor the scenario checks refuse (bank, spacing): draw again
        return made
    raise RuntimeError(f"draw {index}: no feasible corridor in 1000 attempts")


def _try(rng: np.random.Generator, spec: SweepSpec, fam: Family, index: int) -> Draw | None:
    r = fam.ranges
    slots = _i(rng, r["slots"])
    d_s = _u(rng, r["safety_distance_m"])
    v_min = _u(rng, r["speed_min_m_s"], 2)
    v_max = round(v_min + _u(rng, r["speed_span_m_s"], 2), 2)
    plan = AIRFRAME_PLANS.get(fam.airframe)
    if plan is not None:
        v_max = min(v_max, plan[2])
    v_m = round(v_min + _u(rng, r["main_speed_at"]) * (v_max - v_min), 2)
    slot_v = round(min(max(v_m + float(rng.uniform(-1.0, 1.0)), v_min + 1.0), v_max - 1.0), 2)
    r_t = _u(rng, r["transit_link_radius_m"])
    patch = _u(rng, r["patch_length_m"])
    params = CorridorParams(
        slots=slots,
        safety_distance_m=d_s,
        speed_min_m_s=v_min,
        speed_max_m_s=v_max,
        main_lane_speed_m_s=v_m,
        slot_speed_m_s=slot_v,
        transit_link_radius_m=r_t,
        patch_length_m=patch,
    )
    try:
        design = design_corridor(params)
    except (DesignError, ValueError):
        return None
    if design.loiter_separation_m < d_s:
        return None
    q_x = design.loiter_radius_m + r_t
    lap = design.lap_time_s
    # Leavers and their requests.
    n_leave = min(_i(rng, r["leavers"]), slots)
    leave_slots = [int(s) for s in rng.choice(slots, size=n_leave, replace=False)]
    first = _u(rng, (0.0, lap))
    times = [first]
    for _ in range(n_leave - 1):
        times.append(round(times[-1] + _u(rng, r["leaver_spacing_s"]), 3))
    last_decision = times[-1] + lap
    duration = math.ceil(last_decision + 2 * lap + design.patch_max_m / v_m + 30.0)
    # Main-lane traffic, upstream of Q at t = 0, covering the patch at every decision.
    mode = str(rng.choice(fam.traffic))
    lo = design.patch_min_m - fam.ahead_m + v_m * first
    hi = design.patch_max_m + fam.behind_m + v_m * (last_decision + lap)
    gap_at = float(rng.uniform(lo, hi))
    ups: list[float] = []
    d = lo + float(rng.uniform(0.0, d_s))
    gap_done = mode != "gap"
    while d < hi:
        ups.append(d)
        if mode == "sparse":
            step = float(rng.uniform(1.6, 3.0)) * d_s
        elif mode == "packed":
            step = d_s + float(rng.uniform(0.5, 4.0))
        else:
            step = float(rng.uniform(d_s + 0.5, 1.6 * d_s))
        if not gap_done and d >= gap_at:
            step = float(rng.uniform(3.0, 6.0)) * d_s
            gap_done = True
        d += step
    vehicles: list[dict[str, Any]] = []
    vid = 1
    ahead_v = ahead_x = None
    a = RECOVERY_ACCEL_M_S2 if plan is None else plan[1]
    ahead_speeds: np.ndarray | None = None
    """The leader's speeds over the first seconds (``trains``)."""
    ahead_slowed = False
    """... and whether the guard slows it under its plain speeds."""
    for up in ups:
        x = round(q_x - up, 3)
        v: dict[str, Any] = {"id": vid, "lane": "main", "x_m": x}
        speed = v_m
        if rng.uniform() < fam.off_speed_share:
            off = float(rng.uniform(-fam.off_speed_m_s, fam.off_speed_m_s))
            speed = round(min(max(v_m + off, v_min + 0.5), v_max - 0.5), 3)
        if ahead_v is not None and ahead_x is not None:
            # The leader is told V_m too: while it slows to it, at the airframe's rate
            # as its follower does, the pair closes as fast as at the start (ArduPlane
            # airframe, seed 1222 draw 1: 0.8 m under d_s at 2.4 s; the simulator's,
            # starting 2.5 m/s off V_m, seed 20261221 draw 84 of a wide spec: 0.7 m
            # under at 0.9 s). No draw of the shipped specs changes for it.
            reaction = fam.reaction_s + max(ahead_v - v_m, 0.0) / a
            fastest = ahead_v + _recoverable_closing(ahead_x - x - d_s, reaction, a)
            if speed > fastest:
                speed = math.floor(fastest * 1000.0) / 1000.0
            if ahead_slowed and ahead_speeds is not None:
                # A leader slowed under V_m for the UAV ahead of it (a train): its
                # follower closes on it all that while (edge spec, draw 92).
                least = min(speed, v_min + 0.5)
                speed = trains.fastest_start(
                    ahead_speeds, ahead_x - x, d_s, v_m, fam.reaction_s, a,
                    RECOVERY_MARGIN_M, speed, least,
                )  # fmt: skip
        if speed != v_m:
            v["speed_m_s"] = speed
        plain = trains.plain_speeds(speed, v_m, fam.reaction_s, a)
        if ahead_speeds is None or ahead_x is None:
            ahead_speeds, ahead_slowed = plain, False
        else:
            ahead_speeds = trains.guarded_speeds(
                speed, plain, ahead_speeds, ahead_x - x, d_s, v_m, fam.reaction_s, a
            )
            ahead_slowed = trains.slows_under_plain(ahead_speeds, plain)
        ahead_v, ahead_x = speed, x
        vehicles.append(v)
        vid += 1
    # Loiter UAVs: every leaver, and the other slots filled at random.
    requests = []
    for s in range(slots):
        if s in leave_slots or rng.uniform() < 0.5:
            vehicles.append({"id": vid, "lane": "loiter", "slot": s})
            if s in leave_slots:
                requests.append({"vehicle": vid, "reinsert_after_s": times[leave_slots.index(s)]})
            vid += 1
    # Diversions: main-lane UAVs sent into the loiter at random times in the first lap,
    # each still at least 3 s of flight upstream of E then.
    e_x = -(design.loiter_radius_m + r_t)
    # (No draw from the generator without diverters: the other families' draws stay.)
    n_divert = _i(rng, r["diverters"]) if r["diverters"][1] > 0 else 0
    for _ in range(n_divert):
        when = _u(rng, (0.0, lap))
        taken = {q["vehicle"] for q in requests}
        able = [
            v["id"]
            for v in vehicles
            if v["lane"] == "main"
            and v["id"] not in taken
            and v["x_m"] + v.get("speed_m_s", v_m) * when < e_x - 3.0 * v_max
        ]
        if able:
            requests.append({"vehicle": int(rng.choice(able)), "divert_after_s": when})
    # Joiners, into the slots left free. (No draw from the generator without joiners.)
    n_join = _i(rng, r["joiners"]) if r["joiners"][1] > 0 else 0
    if n_join:
        # Room for them: the slots' random fill gives way (the last filled first).
        asked = {q["vehicle"] for q in requests}
        fill = [v for v in vehicles if v["lane"] == "loiter" and v["id"] not in asked]
        free = slots - sum(1 for v in vehicles if v["lane"] == "loiter")
        while free < n_join and fill:
            vehicles.remove(fill.pop())
            free += 1
        assert free >= n_join  # the spec keeps leavers + joiners within the slots
        lane_y = Corridor(design).main_lane_y_m
        starts: list[tuple[float, float]] = []
        for _ in range(n_join):
            for _attempt in range(100):
                angle = float(rng.uniform(0.0, 2.0 * math.pi))
                dist = design.loiter_radius_m + d_s + float(rng.uniform(*JOIN_START_M))
                x, y = dist * math.cos(angle), dist * math.sin(angle)
                if y <= lane_y - d_s - JOIN_CLEAR_M and all(
                    math.hypot(x - sx, y - sy) >= d_s + JOIN_CLEAR_M for sx, sy in starts
                ):
                    break
            else:
                return None
            starts.append((x, y))
            joiner: dict[str, Any] = {
                "id": vid,
                "lane": "loiter",
                "slot": "auto",
                "speed_m_s": _u(rng, (v_min + 1.0, v_max - 1.0), 2),
                "start": {
                    "x_m": round(x, 3),
                    "y_m": round(y, 3),
                    "heading_deg": _u(rng, (0.0, 360.0)),
                },
            }
            vehicles.append(joiner)
            if rng.uniform() < 0.5:
                requests.append({"vehicle": vid, "reinsert_after_s": _u(rng, (0.0, lap))})
            vid += 1
        duration += int(JOIN_EXTRA_S)
    if vid > 255:
        return None
    doc = {
        "name": f"{spec.name}-{index}",
        "duration_s": duration,
        "corridor": {
            "origin": {
                "lat_deg": round(float(rng.uniform(-60.0, 60.0)), 5),
                "lon_deg": round(float(rng.uniform(-179.0, 179.0)), 5),
                "alt_m": round(float(rng.uniform(0.0, 1500.0)), 1),
            },
            "main_lane_bearing_deg": round(float(rng.uniform(0.0, 360.0)), 3),
            "slots": slots,
            "safety_distance_m": d_s,
            "speed_min_m_s": v_min,
            "speed_max_m_s": v_max,
            "main_lane_speed_m_s": v_m,
            "slot_speed_m_s": slot_v,
            "transit_link_radius_m": r_t,
            "patch_length_m": patch,
            "slot_phase_deg": round(float(rng.uniform(0.0, 360.0)), 4),
        },
        "vehicles": vehicles,
        "requests": requests,
    }
    if plan is not None:
        doc["airframe"] = fam.airframe
        doc["guidance"] = {"accel_m_s2": plan[0], "approach_accel_m_s2": plan[1]}
    faults = None if fam.faults is None else replace(fam.faults, seed=spec.seed * 1_000_003 + index)
    header = (
        f"# sweep {spec.name}, draw {index}: family {fam.name}, {mode} traffic, "
        f"{n_leave} leaver(s)" + (f", {n_join} joiner(s)" if n_join else "") + "\n"
    )
    if faults is not None:
        header += f"# flown through faults: loiter-sitl run FILE --loopback --faults {faults}\n"
    text = header + yaml.safe_dump(doc, sort_keys=False)
    numbers = {
        "slots": float(slots),
        "safety_distance_m": d_s,
        "speed_min_m_s": v_min,
        "speed_max_m_s": v_max,
        "main_lane_speed_m_s": v_m,
        "patch_length_m": patch,
        "main_lane_vehicles": float(len(ups)),
    }
    if n_join:
        numbers["joiners"] = float(n_join)
    return Draw(index, fam.name, mode, n_leave, text, numbers, faults)
