# Insertion at the patch front: the first main-lane UAV is 105 m into the patch, so
# the outgoing UAV leaves at V_max. It cannot reach V_max at once, so the planner moves
# t_out back within the free stretch (the decision record says by how much).
name: front
duration_s: 60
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
  - {id: 1, lane: main, x_m: -548}   # 420 m upstream of Q at 12.32 s
  - {id: 2, lane: main, x_m: -603}   # 475 m upstream of Q at 12.32 s
  - {id: 3, lane: main, x_m: -658}   # 530 m upstream of Q at 12.32 s
  - {id: 4, lane: main, x_m: -713}   # 585 m upstream of Q at 12.32 s
  - {id: 5, lane: main, x_m: -768}   # 640 m upstream of Q at 12.32 s
  - {id: 6, lane: main, x_m: -828}   # 700 m upstream of Q at 12.32 s
  - {id: 7, lane: loiter, slot: 0}
requests:
  - {vehicle: 7, reinsert_after_s: 0}
