"""Scenario files (SPEC section 9): load, validate, and lay the vehicles out.

Every error names the file, the key path, the line YAML gives for it, and what was
expected; unknown keys are errors (typos must not pass silently).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from bridge.corridor.design import CorridorDesign, CorridorParams, DesignError, design_corridor
from bridge.corridor.frames import GeoAnchor
from bridge.corridor.lanes import Corridor
from bridge.corridor.slots import LoiterSlots
from bridge.guidance.path_following import MAX_ARC_LEAD_RAD
from bridge.guidance.planner import PlannerConfig
from inputs import InputFileError, compose, construct_scalar, read_text
from mavcodec.signing import SigningError, SigningKey
from sim.profiles import ARDUPLANE_PROFILE, SIM_HDG_TAU_S
from transport.connection import parse_connection
from units import G_M_S2


class ScenarioError(ValueError):
    """A bad scenario file; the message says where and what was expected."""

    def __init__(self, file: str, path: str, line: int | None, message: str) -> None:
        where = f"{file}:{line}" if line is not None else file
        super().__init__(f"{where}: {path}: {message}" if path else f"{where}: {message}")
        self.file, self.path, self.line = file, path, line


@dataclass(frozen=True)
class VehicleSpec:
    id: int
    lane: str
    """'main' or 'loiter'."""
    x_m: float | None = None
    slot: int | None = None
    """A loiter vehicle's slot; None with ``slot_auto``."""
    slot_auto: bool = False
    """``slot: auto`` (an external vehicle): the free slot it can reach soonest, chosen
    when it starts joining (``FleetGuidance`` says which in a ``slot_chosen`` event)."""
    speed_m_s: float | None = None
    source: str = "sim"
    """'sim' (started in the built-in simulator) or 'external' (already flying)."""
    connection: str | None = None
    """How to reach an external vehicle (udpout:, udpin:, tcp:)."""
    profile: str = "auto"
    """'arduplane', 'sim' or 'auto' (from its HEARTBEAT)."""
    signing_key: SigningKey | None = None
    """An external vehicle's MAVLink 2 signing key (``signing_key: FILE``)."""
    start: tuple[float, float, float] | None = None
    """A simulated vehicle that starts off its lane (``start: {x_m, y_m, heading_deg}``):
    corridor x and y and its compass heading at t = 0; it joins its lane in flight, as
    an external vehicle does."""

    @property
    def external(self) -> bool:
        return self.source == "external"

    @property
    def joins(self) -> bool:
        """It joins its lane in flight (external, or simulated with a ``start``)."""
        return self.external or self.start is not None


@dataclass(frozen=True)
class Request:
    vehicle: int
    reinsert_after_s: float


@dataclass(frozen=True)
class Diversion:
    """A scripted diversion of a main-lane vehicle into a free loiter slot: tried from
    ``divert_after_s`` on until it is planned or the vehicle is too close to E."""

    vehicle: int
    divert_after_s: float


@dataclass(frozen=True)
class Scenario:
    name: str
    duration_s: float
    anchor: GeoAnchor
    design: CorridorDesign
    slot_phase_deg: float
    vehicles: tuple[VehicleSpec, ...]
    requests: tuple[Request, ...]
    planner: PlannerConfig
    path: Path | None = None
    diversions: tuple[Diversion, ...] = ()
    airframe: str = "sim"
    """How the simulated vehicles respond (``AIRFRAMES``): the simulator's own airframe,
    or a calibrated real one."""
    corridor: Corridor = field(init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "corridor", Corridor(self.design))

    @property
    def slots(self) -> LoiterSlots:
        p = self.design.params
        return LoiterSlots(
            count=p.slots,
            radius_m=self.design.loiter_radius_m,
            speed_m_s=p.slot_speed_m_s,
            phase_rad=math.radians(self.slot_phase_deg),
        )

    @property
    def simulated(self) -> tuple[VehicleSpec, ...]:
        return tuple(v for v in self.vehicles if not v.external)

    @property
    def external(self) -> tuple[VehicleSpec, ...]:
        return tuple(v for v in self.vehicles if v.external)

    @property
    def lat_ratio(self) -> float:
        """The simulated airframe's achieved over commanded lateral acceleration
        (``SIM_LAT_RATIO``: 1 on the simulator's airframe, 0.73 on the calibrated
        ArduPlane, which sideslips)."""
        return AIRFRAMES[self.airframe].get("SIM_LAT_RATIO", 1.0)

    @property
    def bank_needed_deg(self) -> float:
        """Bank the lanes need from the simulated airframe (``bank_needed_at_deg`` at its
        ``lat_ratio``)."""
        return self.bank_needed_at_deg(self.lat_ratio)

    def bank_needed_at_deg(self, lat_ratio: float) -> float:
        """Bank the lanes need: the transit links flown at V_max, and the loiter circle at
        the slot speed plus the slot keeping's ``SLOT_HEADROOM_M_S``, on an airframe that
        turns with ``lat_ratio`` of the lateral acceleration its bank gives (1: in
        coordinated turns)."""
        p = self.design.params
        link = p.speed_max_m_s**2 / p.transit_link_radius_m
        loiter = (p.slot_speed_m_s + SLOT_HEADROOM_M_S) ** 2 / self.design.loiter_radius_m
        return math.degrees(math.atan(max(link, loiter) / lat_ratio / G_M_S2))

    @property
    def bank_limit_deg(self) -> float:
        """The vehicles' bank limit: what the lanes need, 5 degrees to spare (at least 45,
        ArduPlane's default ROLL_LIMIT_DEG; at most 80)."""
        return min(80.0, max(45.0, math.ceil(self.bank_needed_deg + 5.0)))

    def initial_pose(self, v: VehicleSpec) -> tuple[float, float, float, float]:
        """Corridor (x, y, course, speed) at t = 0."""
        p = self.design.params
        if v.start is not None:
            x, y, heading = v.start
            lane_speed = p.main_lane_speed_m_s if v.lane == "main" else p.slot_speed_m_s
            speed = v.speed_m_s if v.speed_m_s is not None else lane_speed
            return x, y, self.anchor.heading_to_course_rad(heading), speed
        if v.lane == "main":
            assert v.x_m is not None
            speed = v.speed_m_s if v.speed_m_s is not None else p.main_lane_speed_m_s
            return v.x_m, self.corridor.main_lane_y_m, 0.0, speed
        assert v.slot is not None
        a = self.slots.angle_rad(v.slot, 0.0)
        r = self.design.loiter_radius_m
        speed = v.speed_m_s if v.speed_m_s is not None else p.slot_speed_m_s
        return r * math.cos(a), r * math.sin(a), a + math.pi / 2.0, speed

    def fleet_yaml(self) -> str:
        """The simulator's fleet file for these vehicles (east/north of the origin)."""
        vehicles = []
        for v in self.simulated:
            x, y, course, speed = self.initial_pose(v)
            e, n = self.anchor.corridor_to_en(x, y)
            vehicles.append(
                {
                    "sysid": v.id,
                    "east_m": round(e, 6),
                    "north_m": round(n, 6),
                    "up_m": 0.0,
                    "speed_m_s": speed,
                    "heading_deg": round(self.anchor.course_to_heading_deg(course), 9),
                }
            )
        doc = {
            "origin": {
                "lat_deg": self.anchor.lat_deg,
                "lon_deg": self.anchor.lon_deg,
                "alt_m": self.anchor.alt_m,
            },
            "vehicles": vehicles,
        }
        return yaml.safe_dump(doc, sort_keys=False)


# -- loading -------------------------------------------------------------------------


class _Doc:
    """YAML mapped to plain values, with the line of every key path."""

    def __init__(self, file: str, text: str) -> None:
        self.file = file
        self.lines: dict[str, int] = {}
        try:
            node = compose(text, file)
        except InputFileError as exc:
            raise ScenarioError(file, "", exc.line, exc.message) from None
        if node is None:
            raise ScenarioError(file, "", None, "the file is empty")
        self.value = self._convert(node, "")

    def _convert(self, node: yaml.Node, path: str) -> Any:
        self.lines[path] = node.start_mark.line + 1
        if isinstance(node, yaml.MappingNode):
            out: dict[str, Any] = {}
            for k, v in node.value:
                key = str(self._scalar(k, path))
                sub = f"{path}.{key}" if path else key
                if key in out:
                    raise ScenarioError(self.file, sub, k.start_mark.line + 1, "duplicate key")
                self.lines[sub] = k.start_mark.line + 1
                out[key] = self._convert(v, sub)
                self.lines[sub] = k.start_mark.line + 1
            return out
        if isinstance(node, yaml.SequenceNode):
            return [self._convert(v, f"{path}[{i}]") for i, v in enumerate(node.value)]
        return self._scalar(node, path)

    def _scalar(self, node: yaml.Node, path: str) -> Any:
        if not isinstance(node, yaml.ScalarNode):
            raise ScenarioError(self.file, path, node.start_mark.line + 1, "expected a scalar")
        try:
            return construct_scalar(node)
        except yaml.YAMLError as exc:
            raise ScenarioError(self.file, path, node.start_mark.line + 1, str(exc)) from None

    def error(self, path: str, message: str) -> ScenarioError:
        line = self.lines.get(path)
        probe = path
        while line is None and probe:
            probe = probe.rpartition(".")[0] if "." in probe else ""
            line = self.lines.get(probe)
        return ScenarioError(self.file, path, line, message)


def _mapping(
    doc: _Doc, value: Any, path: str, required: set[str], optional: set[str]
) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise doc.error(path, f"expected a mapping with keys {sorted(required | optional)}")
    for key in value:
        if key not in required | optional:
            raise doc.error(
                f"{path}.{key}" if path else key,
                f"unknown key; expected one of {sorted(required | optional)}",
            )
    for key in sorted(required):
        if key not in value:
            raise doc.error(path, f"missing key {key!r}")
    return value


def _number(
    doc: _Doc, value: Any, path: str, *, positive: bool = False, non_negative: bool = False
) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise doc.error(path, f"expected a number, got {value!r}")
    if positive and value <= 0:
        raise doc.error(path, f"expected a number > 0, got {value!r}")
    if non_negative and value < 0:
        raise doc.error(path, f"expected a number >= 0, got {value!r}")
    return float(value)


def _integer(doc: _Doc, value: Any, path: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise doc.error(path, f"expected an integer in {lo}..{hi}, got {value!r}")
    if not lo <= value <= hi:
        raise doc.error(path, f"expected an integer in {lo}..{hi}, got {value}")
    return value


CORRIDOR_NUMBERS = {
    "safety_distance_m": "safety_distance_m",
    "speed_min_m_s": "speed_min_m_s",
    "speed_max_m_s": "speed_max_m_s",
    "main_lane_speed_m_s": "main_lane_speed_m_s",
    "slot_speed_m_s": "slot_speed_m_s",
    "transit_link_radius_m": "transit_link_radius_m",
    "patch_length_m": "patch_length_m",
    "loiter_radius_m": "loiter_radius_m",
    "loiter_separation_m": "loiter_separation_m",
}
SLOT_HEADROOM_M_S = 2.0
"""Speed above V_s the slot keeping may need on the loiter circle."""
MAX_BANK_NEEDED_DEG = 75.0
"""A corridor whose lanes need more bank than this is refused (the limit is 80)."""

PLANNER_KEYS = {"buffer_m", "accel_m_s2", "approach_accel_m_s2", "margin_s"}

AIRFRAMES: dict[str, dict[str, float]] = {"sim": {}, "arduplane": ARDUPLANE_PROFILE}
"""A scenario's ``airframe``: the parameters it sets on the simulated vehicles over the
corridor's (``bridge.launch.sim_params``). ``sim``: the simulator's own airframe, which
changes speed at the planner's ``accel_m_s2`` and turns as commanded; ``arduplane``:
the calibrated default ArduPlane SITL airframe (``sim.profiles.ARDUPLANE_PROFILE``),
which changes speed at about 0.55 m/s2, tops out at 32.7 m/s and sideslips in turns."""


def load_scenario(path: str | Path, *, service: bool = False) -> Scenario:
    p = Path(path)
    try:
        text = read_text(p)
    except InputFileError as exc:
        raise ScenarioError(str(p), "", None, exc.message) from None
    return parse_scenario(text, str(p), p, service=service)


def parse_scenario(
    text: str, file: str = "<scenario>", path: Path | None = None, *, service: bool = False
) -> Scenario:
    """A scenario file; ``service``: a service configuration (``loiter-sitl serve``), the
    same corridor and vehicles with no duration and no scripted requests (it runs until
    stopped; reinsertions are the operator's)."""
    doc = _Doc(file, text)
    if service:
        for key in ("duration_s", "requests"):
            if isinstance(doc.value, dict) and key in doc.value:
                raise doc.error(
                    key,
                    f"a service configuration has no {key}: the service runs until stopped "
                    f"and reinsertions are requested by the operator",
                )
        top = _mapping(
            doc, doc.value, "", {"name", "corridor", "vehicles"}, {"guidance", "airframe"}
        )
    else:
        top = _mapping(
            doc,
            doc.value,
            "",
            {"name", "duration_s", "corridor", "vehicles"},
            {"requests", "guidance", "airframe"},
        )
    name = top["name"]
    if not isinstance(name, str) or not name:
        raise doc.error("name", f"expected a non-empty string, got {name!r}")
    duration = math.inf if service else _number(doc, top["duration_s"], "duration_s", positive=True)

    c = _mapping(
        doc,
        top["corridor"],
        "corridor",
        {"origin", "main_lane_bearing_deg", "slots"},
        set(CORRIDOR_NUMBERS) | {"slot_phase_deg"},
    )
    o = _mapping(doc, c["origin"], "corridor.origin", {"lat_deg", "lon_deg", "alt_m"}, set())
    lat = _number(doc, o["lat_deg"], "corridor.origin.lat_deg")
    lon = _number(doc, o["lon_deg"], "corridor.origin.lon_deg")
    alt = _number(doc, o["alt_m"], "corridor.origin.alt_m")
    bearing = _number(doc, c["main_lane_bearing_deg"], "corridor.main_lane_bearing_deg")
    try:
        anchor = GeoAnchor(lat_deg=lat, lon_deg=lon, alt_m=alt, bearing_deg=bearing % 360.0)
    except ValueError as exc:
        raise doc.error("corridor.origin", str(exc)) from exc
    slots = _integer(doc, c["slots"], "corridor.slots", 2, 360)
    values: dict[str, Any] = {"slots": slots}
    defaults = CorridorParams()
    for key, attr in CORRIDOR_NUMBERS.items():
        if key in c:
            values[attr] = _number(doc, c[key], f"corridor.{key}")
        elif key in ("loiter_radius_m", "loiter_separation_m") or (
            key == "patch_length_m" and "loiter_separation_m" in c
        ):
            values[attr] = None
        else:
            values[attr] = getattr(defaults, attr)
    try:
        design = design_corridor(CorridorParams(**values))
    except DesignError as exc:
        key = str(exc).split(" ", 1)[0]
        sub = f"corridor.{key}" if key in c else "corridor"
        raise doc.error(sub, f"impossible corridor: {exc}") from exc
    phase = _number(doc, c.get("slot_phase_deg", 0.0), "corridor.slot_phase_deg")

    vehicles = _vehicles(doc, top["vehicles"], design, path.parent if path else None)
    requests, diversions = _requests(doc, top.get("requests", []), vehicles)
    planner = _planner(doc, top.get("guidance", {}))
    airframe = _airframe(doc, top.get("airframe", "sim"), design, planner)
    scenario = Scenario(
        name=name,
        duration_s=duration,
        anchor=anchor,
        design=design,
        slot_phase_deg=phase,
        vehicles=vehicles,
        requests=requests,
        planner=planner,
        path=path,
        diversions=diversions,
        airframe=airframe,
    )
    if scenario.bank_needed_deg > MAX_BANK_NEEDED_DEG:
        p = design.params
        raise doc.error(
            "corridor",
            f"impossible corridor: flying it needs a bank of {scenario.bank_needed_deg:.1f} "
            f"degrees (transit link R_T = {p.transit_link_radius_m:g} m at V_max = "
            f"{p.speed_max_m_s:g} m/s, loiter circle R_L = {design.loiter_radius_m:.1f} m at "
            f"V_s + {SLOT_HEADROOM_M_S:g} = {p.slot_speed_m_s + SLOT_HEADROOM_M_S:g} m/s); at "
            f"most {MAX_BANK_NEEDED_DEG:g} is flown: a larger transit_link_radius_m, more "
            f"slots or a lower slot_speed_m_s",
        )
    _check_separation(doc, scenario)
    return scenario


def _vehicles(
    doc: _Doc, value: Any, design: CorridorDesign, base_dir: Path | None
) -> tuple[VehicleSpec, ...]:
    """``base_dir``: where relative key file paths start (the scenario's folder)."""
    if not isinstance(value, list) or not value:
        raise doc.error("vehicles", "expected a non-empty list of vehicles")
    p = design.params
    out: list[VehicleSpec] = []
    seen_ids: dict[int, str] = {}
    seen_slots: dict[int, str] = {}
    auto_slots: list[str] = []
    for k, v in enumerate(value):
        path = f"vehicles[{k}]"
        m = _mapping(
            doc,
            v,
            path,
            {"id", "lane"},
            {"x_m", "slot", "speed_m_s", "source", "connection", "profile", "signing_key", "start"},
        )
        source = m.get("source", "sim")
        if source not in ("sim", "external"):
            raise doc.error(f"{path}.source", f"expected 'sim' or 'external', got {source!r}")
        connection = m.get("connection")
        if source == "external":
            if not isinstance(connection, str):
                raise doc.error(
                    path, "an external vehicle needs 'connection' (for example tcp:127.0.0.1:5760)"
                )
            try:
                parse_connection(connection)
            except ValueError as exc:
                raise doc.error(f"{path}.connection", str(exc)) from exc
        elif connection is not None:
            raise doc.error(f"{path}.connection", "only an external vehicle has a connection")
        profile = m.get("profile", "auto")
        if profile not in ("auto", "arduplane", "sim"):
            raise doc.error(
                f"{path}.profile", f"expected 'auto', 'arduplane' or 'sim', got {profile!r}"
            )
        key = None
        if "signing_key" in m:
            if source != "external":
                raise doc.error(
                    f"{path}.signing_key",
                    "only an external vehicle has its own key (give the simulator's with "
                    "--signing-key)",
                )
            if not isinstance(m["signing_key"], str) or not m["signing_key"]:
                raise doc.error(f"{path}.signing_key", "expected a key file path")
            key_path = Path(m["signing_key"]).expanduser()
            if not key_path.is_absolute() and base_dir is not None:
                key_path = base_dir / key_path
            try:
                key = SigningKey.from_file(key_path)
            except SigningError as exc:
                raise doc.error(f"{path}.signing_key", str(exc)) from None
        start = None
        if "start" in m:
            if source == "external":
                raise doc.error(
                    f"{path}.start", "an external vehicle starts wherever it is (no start)"
                )
            sm = _mapping(doc, m["start"], f"{path}.start", {"x_m", "y_m", "heading_deg"}, set())
            start = (
                _number(doc, sm["x_m"], f"{path}.start.x_m"),
                _number(doc, sm["y_m"], f"{path}.start.y_m"),
                _number(doc, sm["heading_deg"], f"{path}.start.heading_deg"),
            )
        extra = {
            "source": source,
            "connection": connection,
            "profile": profile,
            "signing_key": key,
            "start": start,
        }
        vid = _integer(doc, m["id"], f"{path}.id", 1, 254)
        if vid in seen_ids:
            raise doc.error(f"{path}.id", f"duplicate vehicle id {vid} (also {seen_ids[vid]})")
        seen_ids[vid] = path
        lane = m["lane"]
        speed = None
        if "speed_m_s" in m:
            speed = _number(doc, m["speed_m_s"], f"{path}.speed_m_s")
            if not p.speed_min_m_s <= speed <= p.speed_max_m_s:
                raise doc.error(
                    f"{path}.speed_m_s",
                    f"expected a speed in [{p.speed_min_m_s:g}, {p.speed_max_m_s:g}] m/s, "
                    f"got {speed:g}",
                )
        if lane == "main":
            if "slot" in m:
                raise doc.error(f"{path}.slot", "a main-lane vehicle has no slot (use x_m)")
            if "x_m" not in m:
                raise doc.error(path, "missing key 'x_m' (corridor x at t = 0)")
            out.append(
                VehicleSpec(
                    vid,
                    "main",
                    x_m=_number(doc, m["x_m"], f"{path}.x_m"),
                    speed_m_s=speed,
                    **extra,
                )
            )
        elif lane == "loiter":
            if "x_m" in m:
                raise doc.error(f"{path}.x_m", "a loiter vehicle has a slot, not x_m")
            if "slot" not in m:
                raise doc.error(path, f"missing key 'slot' (0..{p.slots - 1}, or auto)")
            if m["slot"] == "auto":
                if source != "external" and start is None:
                    raise doc.error(
                        f"{path}.slot",
                        "'auto' is for a vehicle that joins in flight (external, or with a "
                        f"start); a simulated one starts in its slot: give one of "
                        f"0..{p.slots - 1}",
                    )
                auto_slots.append(path)
                out.append(VehicleSpec(vid, "loiter", slot_auto=True, speed_m_s=speed, **extra))
                continue
            slot = _integer(doc, m["slot"], f"{path}.slot", 0, p.slots - 1)
            if slot in seen_slots:
                raise doc.error(f"{path}.slot", f"slot {slot} is taken by {seen_slots[slot]}")
            seen_slots[slot] = path
            out.append(VehicleSpec(vid, "loiter", slot=slot, speed_m_s=speed, **extra))
        else:
            raise doc.error(f"{path}.lane", f"expected 'main' or 'loiter', got {lane!r}")
    if len(seen_slots) + len(auto_slots) > p.slots:
        raise doc.error(
            auto_slots[-1] if auto_slots else "vehicles",
            f"{len(seen_slots) + len(auto_slots)} loiter vehicles for {p.slots} slots",
        )
    return tuple(out)


def _requests(
    doc: _Doc, value: Any, vehicles: tuple[VehicleSpec, ...]
) -> tuple[tuple[Request, ...], tuple[Diversion, ...]]:
    """``{vehicle, reinsert_after_s}`` for a loiter vehicle, ``{vehicle, divert_after_s}``
    for a main-lane vehicle."""
    if not isinstance(value, list):
        raise doc.error("requests", "expected a list of requests")
    lanes = {v.id: v.lane for v in vehicles}
    out: list[Request] = []
    diversions: list[Diversion] = []
    for k, r in enumerate(value):
        path = f"requests[{k}]"
        divert = isinstance(r, dict) and "divert_after_s" in r
        key = "divert_after_s" if divert else "reinsert_after_s"
        m = _mapping(doc, r, path, {"vehicle", key}, set())
        vid = _integer(doc, m["vehicle"], f"{path}.vehicle", 1, 254)
        if vid not in lanes:
            raise doc.error(f"{path}.vehicle", f"no vehicle {vid} in 'vehicles'")
        want = "main" if divert else "loiter"
        if lanes[vid] != want:
            raise doc.error(
                f"{path}.vehicle",
                f"vehicle {vid} is on the {lanes[vid]} lane; only "
                + (
                    "main-lane vehicles can be diverted (divert_after_s)"
                    if divert
                    else "loiter vehicles can be reinserted (reinsert_after_s)"
                ),
            )
        if any(q.vehicle == vid for q in out) or any(q.vehicle == vid for q in diversions):
            raise doc.error(f"{path}.vehicle", f"vehicle {vid} already has a request")
        when = _number(doc, m[key], f"{path}.{key}", non_negative=True)
        if divert:
            diversions.append(Diversion(vid, when))
        else:
            out.append(Request(vid, when))
    return tuple(out), tuple(diversions)


def _planner(doc: _Doc, value: Any) -> PlannerConfig:
    m = _mapping(doc, value, "guidance", set(), PLANNER_KEYS)
    kwargs: dict[str, Any] = {
        k: _number(doc, v, f"guidance.{k}", non_negative=True) for k, v in m.items()
    }
    try:
        return PlannerConfig(**kwargs)
    except ValueError as exc:
        raise doc.error("guidance", str(exc)) from exc


def _airframe(doc: _Doc, value: Any, design: CorridorDesign, planner: PlannerConfig) -> str:
    """The simulated vehicles' airframe; the plans must be ones it can fly: a corridor
    no faster than its top speed, and speed changes planned no faster than it makes
    them (an ArduPlane asked by plans made for 3 m/s2 falls behind every one of them,
    and the main lane's room-making with it)."""
    if not isinstance(value, str) or value not in AIRFRAMES:
        raise doc.error("airframe", f"expected one of {', '.join(AIRFRAMES)}, got {value!r}")
    params = AIRFRAMES[value]
    top = params.get("SIM_THR_VMAX")
    v_max = design.params.speed_max_m_s
    if top is not None and v_max > top:
        raise doc.error(
            "corridor.speed_max_m_s",
            f"{v_max:g} m/s is over the {value} airframe's top speed, {top:g} m/s: plans up "
            f"to V_max would be flown slower than planned; at most {top:g}",
        )
    _check_turn_rate(doc, value, design)
    rate = params.get("SIM_ACCEL_MAX")
    if rate is not None:
        for key in ("accel_m_s2", "approach_accel_m_s2"):
            planned = getattr(planner, key)
            if planned > rate:
                raise doc.error(
                    f"guidance.{key}",
                    f"{planned:g} m/s2 is faster than the {value} airframe changes speed "
                    f"({rate:g} m/s2): its plans would fall behind; set guidance.{key} to "
                    f"at most {rate:g}",
                )
    return value


TURN_RATE_SHARE = 0.8
"""The share of an airframe's fastest turn (``airframe_turn_rate_rad_s``) its lanes may
need; the rest corrects the radial error. Measured on the ArduPlane airframe's campaign
(``scenarios/sweeps/arduplane.yaml``, 2026-12-19): every draw whose loiter circle
needed up to 0.83 of it (at V_s + 2) reinserted all its leavers; every draw needing
0.834 or more left a UAV unable to hold its slot, outside the circle and behind."""


def airframe_turn_rate_rad_s(airframe: str) -> float:
    """The fastest an airframe holds a turn through its course loop: its turn rate is
    its course error over ``SIM_HDG_TAU``, the arc law's lead is at most
    ``MAX_ARC_LEAD_RAD``, and it flies ``SIM_LAT_RATIO`` of that turn (it sideslips).
    The calibrated ArduPlane: 0.73 x 90 deg / 2 s = 0.57 rad/s; the simulator's own
    airframe: 90 deg / 1 s = 1.57 rad/s."""
    params = AIRFRAMES[airframe]
    tau = params.get("SIM_HDG_TAU", SIM_HDG_TAU_S)
    return params.get("SIM_LAT_RATIO", 1.0) * MAX_ARC_LEAD_RAD / tau


def _check_turn_rate(doc: _Doc, airframe: str, design: CorridorDesign) -> None:
    """A calibrated airframe's course loop must turn as fast as the lanes do: the
    transit links at V_max and the loiter circle at V_s + ``SLOT_HEADROOM_M_S``. On a
    tighter circle it flies a wider one, behind its slot at its top speed (faster only
    widens it), and a UAV diverted into the next slot on plan closes on it (sweep
    arduplane draw 159: 17 m at d_s 50)."""
    fastest = airframe_turn_rate_rad_s(airframe)
    w_max = TURN_RATE_SHARE * fastest
    p = design.params
    lanes = (
        ("transit links need", p.speed_max_m_s, p.transit_link_radius_m, "V_max"),
        (
            "loiter circle needs",
            p.slot_speed_m_s + SLOT_HEADROOM_M_S,
            design.loiter_radius_m,
            "V_s + 2",
        ),
    )
    for name, speed, radius, at in lanes:
        if speed / radius > w_max + 1e-9:
            raise doc.error(
                "corridor",
                f"the {airframe} airframe turns at most {fastest:.3f} rad/s (its course loop), "
                f"of which its lanes may need {TURN_RATE_SHARE:g} ({w_max:.3f} rad/s), and "
                f"its {name} {speed / radius:.3f} rad/s (R = {radius:.1f} m at "
                f"{at} = {speed:g} m/s): it would fly them wide and fall behind; at least "
                f"R = {speed / w_max:.1f} m at that speed (a larger transit_link_radius_m, "
                f"or fewer slots or a larger safety_distance_m for the loiter circle), or "
                f"slower lanes",
            )


def _check_separation(doc: _Doc, s: Scenario) -> None:
    d_s = s.design.params.safety_distance_m
    # External vehicles are wherever they are; they join their lanes in flight.
    poses = [(k, v, s.initial_pose(v)) for k, v in enumerate(s.vehicles) if not v.external]
    for a in range(len(poses)):
        for b in range(a + 1, len(poses)):
            ka, va, pa = poses[a]
            kb, vb, pb = poses[b]
            dist = math.hypot(pa[0] - pb[0], pa[1] - pb[1])
            if dist < d_s:
                raise doc.error(
                    f"vehicles[{kb}]",
                    f"vehicle {vb.id} starts {dist:.1f} m from vehicle {va.id} "
                    f"(vehicles[{ka}]), closer than safety_distance_m = {d_s:g} m",
                )
