# Insertion at the patch end: the main-lane UAVs are packed from the patch front and
# the only room is behind the last one; the outgoing UAV flies near V_min.
name: end
duration_s: 70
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
  - {id: 2, lane: main, x_m: -503}   # 375 m upstream of Q at 12.32 s
  - {id: 3, lane: main, x_m: -558}   # 430 m upstream of Q at 12.32 s
  - {id: 4, lane: main, x_m: -613}   # 485 m upstream of Q at 12.32 s
  - {id: 5, lane: main, x_m: -668}   # 540 m upstream of Q at 12.32 s
  - {id: 6, lane: main, x_m: -723}   # 595 m upstream of Q at 12.32 s
  - {id: 7, lane: loiter, slot: 0}
requests:
  - {vehicle: 7, reinsert_after_s: 0}
