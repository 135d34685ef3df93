from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.corridor import Corridor, GeoAnchor, Lane, course_to_heading_deg, heading_to_course_rad
from bridge.corridor.geometry import Arc, Line
from bridge.edge import Decoder
from units import wrap_pi


def _close(a: tuple[float, float], b: tuple[float, float], tol: float = 1e-9) -> bool:
    return math.hypot(a[0] - b[0], a[1] - b[1]) < tol


def test_named_points(corridor: Corridor) -> None:
    y_m = 100.0 + 215.33629385640822 + 80.0
    assert corridor.main_lane_y_m == pytest.approx(y_m)
    assert _close(corridor.D, (100.0, 0.0))
    assert _close(corridor.Q, (180.0, y_m))
    assert _close(corridor.E, (-180.0, y_m))
    assert corridor.outgoing_path_m == pytest.approx(441.0)


def test_every_junction_is_continuous_in_position_and_course(corridor: Corridor) -> None:
    for j in corridor.junctions:
        src, dst = corridor.segments[j.src], corridor.segments[j.dst]
        assert _close(src.point(j.src_m), dst.point(j.dst_m), 1e-9), j
        dc = wrap_pi(src.course_rad(j.src_m) - dst.course_rad(j.dst_m))
        assert abs(dc) < 1e-12, j


def test_routes_are_continuous(corridor: Corridor) -> None:
    for route in (corridor.outgoing_route(), corridor.incoming_route()):
        for off, seg in zip(route.offsets_m[1:], route.segments[1:], strict=True):
            before = route.point(off - 1e-7)
            assert _close(before, seg.point(0.0), 1e-6)
            s = np.array([off - 1e-7, off + 1e-7])
            pts = route.points(s)
            assert np.hypot(*(pts[0] - pts[1])) < 1e-6


def test_transit_arcs_radii_and_turn_directions(corridor: Corridor) -> None:
    out_link = corridor.segments[Lane.OUT_LINK]
    in_link = corridor.segments[Lane.IN_LINK]
    loiter = corridor.segments[Lane.LOITER]
    assert isinstance(out_link, Arc) and isinstance(in_link, Arc) and isinstance(loiter, Arc)
    for arc in (out_link, in_link):
        assert arc.radius == pytest.approx(80.0)
        assert arc.curvature_1_m(1.0) == pytest.approx(-1.0 / 80.0)  # clockwise
        assert arc.length_m == pytest.approx(math.pi * 80.0 / 2.0)
        for s in np.linspace(0, arc.length_m, 7):
            x, y = arc.point(float(s))
            assert math.hypot(x - arc.center[0], y - arc.center[1]) == pytest.approx(80.0)
    assert _close(out_link.center, corridor.A)
    assert loiter.curvature_1_m(0.0) == pytest.approx(1.0 / 100.0)  # counter-clockwise
    assert loiter.length_m == pytest.approx(2 * math.pi * 100.0)


def test_course_along_the_outgoing_branch(corridor: Corridor) -> None:
    route = corridor.outgoing_route()
    assert route.course_rad(0.0) == pytest.approx(math.pi / 2)  # leaves D heading +y
    assert route.course_rad(441.0 - 1e-9) == pytest.approx(0.0, abs=1e-6)  # merges heading +x
    assert route.course_rad(1000.0) == pytest.approx(0.0)  # on along the main lane
    assert route.curvature_1_m(400.0) == pytest.approx(-1 / 80.0)


def test_line_projection_signs() -> None:
    line = Line("l", (0.0, 0.0), math.pi / 2, 10.0)
    p = line.project(-2.0, 3.0)
    assert p.along_m == pytest.approx(3.0)
    assert p.cross_m == pytest.approx(2.0)  # left of travel is positive
    assert line.project(1.0, -4.0).along_m == pytest.approx(-4.0)


def test_arc_projection_signs_and_wrap() -> None:
    ccw = Arc("c", (0.0, 0.0), 100.0, 0.0, 2 * math.pi)
    p = ccw.project(0.0, 90.0)  # inside the circle, at a quarter lap
    assert p.along_m == pytest.approx(50 * math.pi)
    assert p.cross_m == pytest.approx(10.0)  # inside = left for counter-clockwise
    p = ccw.project(100.0, -1e-9)
    assert p.along_m == pytest.approx(2 * math.pi * 100.0)
    cw = Arc("w", (0.0, 0.0), 80.0, math.pi / 2, -math.pi / 2)
    p = cw.project(0.0, 90.0)
    assert p.along_m == pytest.approx(0.0, abs=1e-9)
    assert p.cross_m == pytest.approx(10.0)  # outside = left for clockwise
    before = cw.project(-10.0, 80.0)
    assert before.along_m < 0  # before the start, not wrapped to the far end


def test_projection_recovers_points_on_every_segment(corridor: Corridor) -> None:
    for lane, seg in corridor.segments.items():
        length = seg.length_m if math.isfinite(seg.length_m) else 500.0
        for s in np.linspace(0.01, length - 0.01, 9):
            x, y = seg.point(float(s))
            proj = seg.project(x, y)
            assert proj.along_m == pytest.approx(s, abs=1e-6), lane
            assert proj.cross_m == pytest.approx(0.0, abs=1e-6), lane


def test_nearest_lane(corridor: Corridor) -> None:
    assert corridor.nearest_lane(0.0, corridor.main_lane_y_m + 3)[0] is Lane.MAIN
    assert corridor.nearest_lane(101.0, 150.0)[0] is Lane.OUT_LANE
    assert corridor.nearest_lane(0.0, -99.0)[0] is Lane.LOITER


@pytest.mark.parametrize("bearing", [0.0, 37.5, 90.0, 181.0, 270.0, 359.0])
def test_geodetic_round_trip_within_a_centimetre(bearing: float) -> None:
    anchor = GeoAnchor(lat_deg=21.25, lon_deg=81.63, alt_m=100.0, bearing_deg=bearing)
    rng = np.random.default_rng(1)
    for x, y in rng.uniform(-5000, 5000, size=(50, 2)):
        lat, lon, alt = anchor.corridor_to_geodetic(float(x), float(y), 30.0)
        x2, y2, up = anchor.geodetic_to_corridor(lat, lon, alt)
        assert math.hypot(x2 - x, y2 - y) < 0.01
        assert up == pytest.approx(30.0, abs=0.01)


def test_geodetic_round_trip_far_north_and_south() -> None:
    for lat0 in (-60.0, 0.0, 65.0):
        anchor = GeoAnchor(lat_deg=lat0, lon_deg=-179.9, alt_m=0.0, bearing_deg=45.0)
        lat, lon, alt = anchor.corridor_to_geodetic(3000.0, -2000.0)
        x, y, _ = anchor.geodetic_to_corridor(lat, lon, alt)
        assert math.hypot(x - 3000.0, y + 2000.0) < 0.01


def test_geodetic_directions() -> None:
    east = GeoAnchor(lat_deg=21.25, lon_deg=81.63, alt_m=100.0, bearing_deg=90.0)
    lat, lon, _ = east.corridor_to_geodetic(1000.0, 0.0)  # main lane flows east
    assert lon > 81.63 and lat == pytest.approx(21.25, abs=1e-4)
    lat, lon, _ = east.corridor_to_geodetic(0.0, 1000.0)  # +y is to the left: north
    assert lat > 21.25 and lon == pytest.approx(81.63, abs=1e-6)
    # 1000 m of latitude is about 0.00904 deg here.
    assert lat - 21.25 == pytest.approx(1000.0 / 110_700.0, rel=0.01)
    north = GeoAnchor(lat_deg=21.25, lon_deg=81.63, alt_m=100.0, bearing_deg=0.0)
    e, n = north.corridor_to_en(10.0, 5.0)  # +x north, +y west
    assert (e, n) == pytest.approx((-5.0, 10.0))


@pytest.mark.parametrize(
    ("bearing", "course_deg", "heading"),
    [
        (90.0, 0.0, 90.0),  # along the flow of an eastbound lane
        (90.0, 90.0, 0.0),  # corridor +y is north
        (90.0, -90.0, 180.0),
        (90.0, 180.0, 270.0),
        (0.0, 0.0, 0.0),
        (0.0, 90.0, 270.0),  # left of a northbound flow is west
        (30.0, -45.0, 75.0),
        (350.0, -20.0, 10.0),  # wraps through north
    ],
)
def test_compass_heading_conventions_both_ways(
    bearing: float, course_deg: float, heading: float
) -> None:
    h = course_to_heading_deg(math.radians(course_deg), bearing)
    assert h == pytest.approx(heading)
    assert 0.0 <= h < 360.0
    back = heading_to_course_rad(heading, bearing)
    assert wrap_pi(back - math.radians(course_deg)) == pytest.approx(0.0, abs=1e-12)


def test_anchor_rejects_polar_origin() -> None:
    with pytest.raises(ValueError, match="latitude"):
        GeoAnchor(lat_deg=89.0, lon_deg=0.0, alt_m=0.0, bearing_deg=0.0)


def _random_anchor(rng: np.random.Generator) -> GeoAnchor:
    """A corridor anywhere on Earth off the poles, at any height and bearing."""
    return GeoAnchor(
        float(rng.uniform(-80, 80)),
        float(rng.uniform(-180, 180)),
        float(rng.uniform(-100, 3000)),
        float(rng.uniform(0, 360)),
    )


def test_the_fused_fix_conversion_gives_the_same_bits_as_the_chain() -> None:
    """``GeoAnchor.fix_to_corridor`` (the station's hot path) is geodetic_to_corridor
    plus heading_to_course_rad of the velocity, bit for bit, anywhere on Earth."""
    rng = np.random.default_rng(7)
    for _ in range(3000):
        a = _random_anchor(rng)
        lat = round((a.lat_deg + float(rng.uniform(-0.05, 0.05))) * 1e7)
        lon = round((a.lon_deg + float(rng.uniform(-0.05, 0.05))) * 1e7)
        alt = int(rng.integers(-100_000, 3_000_000))
        vn, ve = (int(v) for v in rng.integers(-4000, 4000, size=2))
        x, y, up = a.geodetic_to_corridor(lat / 1e7, lon / 1e7, alt / 1000.0)
        course = a.heading_to_course_rad(math.degrees(math.atan2(ve, vn)) % 360.0)
        assert a.fix_to_corridor(lat, lon, alt, vn, ve) == (
            x,
            y,
            up,
            math.hypot(vn, ve) / 100.0,
            course,
        )


def test_a_frame_of_fixes_converts_to_the_same_bits_as_one_at_a_time() -> None:
    """The in-process loop decodes each tick's fixes in one compiled loop
    (``Decoder.fixes``), the MAVLink loops one datagram at a time (``Decoder.fix``): the
    two give the same bits, or an in-process run would drift from its lockstep twin.
    Off-globe positions and impossible speeds are dropped by both."""
    rng = np.random.default_rng(11)
    for _ in range(40):
        a = _random_anchor(rng)
        n = 500
        lat = np.round((a.lat_deg + rng.uniform(-0.05, 0.05, n)) * 1e7).astype(np.int32)
        lon = np.round((a.lon_deg + rng.uniform(-0.05, 0.05, n)) * 1e7).astype(np.int32)
        alt = rng.integers(-100_000, 3_000_000, n).astype(np.int32)
        vx = rng.integers(-32000, 32000, n).astype(np.int16)
        vy = rng.integers(-32000, 32000, n).astype(np.int16)
        lat[::97] = 950_000_000  # off the globe, each way and at int32's ends
        lat[5::89] = -(2**31)
        lon[3::83] = 1_800_000_001
        lon[7::79] = -(2**31)
        # Speeds at the plausibility bound (20,000 cm/s) and just past it, each way.
        for k, (n_cm, e_cm) in enumerate(
            [(20000, 0), (16000, 12000), (-12000, 16000), (16000, 12001), (0, -20001)]
        ):
            vx[11 + 7 * k], vy[11 + 7 * k] = n_cm, e_cm
        t_ms = rng.integers(0, 2**32, n).astype(np.uint32)
        one, batch = Decoder(a), Decoder(a)
        singles = [
            one.fix(int(t), int(la), int(lo), int(al), int(x), int(y))
            for t, la, lo, al, x, y in zip(t_ms, lat, lon, alt, vx, vy, strict=True)
        ]
        batched = batch.fixes(t_ms, lat, lon, alt, vx, vy)
        assert [repr(f) for f in batched] == [repr(f) for f in singles]
        assert batch.bad_fixes == one.bad_fixes > 0
        assert singles[11] is not None and singles[11 + 7 * 3] is None  # at, past the bound
