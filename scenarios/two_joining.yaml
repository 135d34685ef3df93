# Two simulated vehicles on the calibrated ArduPlane airframe join the loiter at once,
# each from where it happens to be (start: corridor x/y and compass heading at t = 0),
# as two ArduPlane SITLs after take-off do (tests/test_arduplane_sitl.py), among the
# SITL scenario's main-lane traffic; then each is reinserted. The starts are those of a
# seeded draw in which the two came 3.6 m apart when the join guard could only change
# speed (README: Join guard).
name: two-joining
duration_s: 200
airframe: arduplane
corridor:
  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}
  main_lane_bearing_deg: 90
  slots: 6
  safety_distance_m: 50
  speed_min_m_s: 15
  speed_max_m_s: 32
  main_lane_speed_m_s: 25
  slot_speed_m_s: 25
  transit_link_radius_m: 80
  patch_length_m: 420
  slot_phase_deg: 183.53
guidance:
  accel_m_s2: 0.6
  approach_accel_m_s2: 0.48
vehicles:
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
  - {id: 14, lane: main, x_m: -600}
  - {id: 1, lane: loiter, slot: auto, speed_m_s: 21.73, start: {x_m: 219.2, y_m: -24.7, heading_deg: 304.1}}
  - {id: 2, lane: loiter, slot: auto, speed_m_s: 25.84, start: {x_m: 204.1, y_m: 275.0, heading_deg: 149.6}}
requests:
  - {vehicle: 1, reinsert_after_s: 20}  # 20 s in its slot after the join, then out
  - {vehicle: 2, reinsert_after_s: 0}
