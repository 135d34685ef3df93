# One external ArduPlane (SITL or a real aircraft's telemetry link) in a loiter slot with
# simulated main-lane traffic. The service first guides it into the free slot it can
# reach soonest (slot: auto; or give a slot number), the join phase, then reinserts it.
# See "Flying ArduPlane SITL" in the README: the vehicle must
# be flying in GUIDED (loiter-sitl takeoff), with AIRSPEED_MIN <= 15, AIRSPEED_MAX >= 35
# and a bank limit for the 80 m transit links at 35 m/s (ROLL_LIMIT_DEG 65).
name: sitl-arduplane
duration_s: 240
corridor:
  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}
  main_lane_bearing_deg: 90
  slots: 6
  safety_distance_m: 50
  speed_min_m_s: 15
  speed_max_m_s: 35
  main_lane_speed_m_s: 25
  slot_speed_m_s: 25
  transit_link_radius_m: 80
  patch_length_m: 420
  slot_phase_deg: 183.53
vehicles:
  - {id: 2, lane: main, x_m: -600}
  - {id: 3, lane: main, x_m: -850}
  - {id: 4, lane: main, x_m: -1100}
  - {id: 5, lane: main, x_m: -1350}
  - {id: 6, lane: main, x_m: -1600}
  - {id: 7, lane: main, x_m: -1850}
  - {id: 8, lane: main, x_m: -2100}
  - {id: 9, lane: main, x_m: -2350}
  - {id: 10, lane: main, x_m: -2600}
  - {id: 11, lane: main, x_m: -2850}
  - {id: 12, lane: main, x_m: -3100}
  - {id: 13, lane: main, x_m: -3350}
  - {id: 1, lane: loiter, slot: auto, source: external, connection: "tcp:127.0.0.1:5760", profile: arduplane}
requests:
  - {vehicle: 1, reinsert_after_s: 20}  # 20 s in its slot after the join, then out
