# Patch too full: nine main-lane UAVs 51 m apart fill the 420 m patch (dP < m (d_s +
# buffer)), so the UAV keeps loitering; on its next pass of D, one lap (25.1 s) later,
# the traffic has moved on and it is reinserted.
name: defer
duration_s: 75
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
  - {id: 1, lane: main, x_m: -448}   # 320 m upstream of Q at 12.32 s
  - {id: 2, lane: main, x_m: -499}   # 371 m upstream of Q at 12.32 s
  - {id: 3, lane: main, x_m: -550}   # 422 m upstream of Q at 12.32 s
  - {id: 4, lane: main, x_m: -601}   # 473 m upstream of Q at 12.32 s
  - {id: 5, lane: main, x_m: -652}   # 524 m upstream of Q at 12.32 s
  - {id: 6, lane: main, x_m: -703}   # 575 m upstream of Q at 12.32 s
  - {id: 7, lane: main, x_m: -754}   # 626 m upstream of Q at 12.32 s
  - {id: 8, lane: main, x_m: -805}   # 677 m upstream of Q at 12.32 s
  - {id: 9, lane: main, x_m: -856}   # 728 m upstream of Q at 12.32 s
  - {id: 10, lane: loiter, slot: 0}
requests:
  - {vehicle: 10, reinsert_after_s: 0}
