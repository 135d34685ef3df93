# A main-lane UAV 15 m ahead of the patch front, outside the patch: the paper's check
# sees a free patch front and would insert 15 m behind it. The planner sees it and moves
# the insertion point back to d_s + buffer behind it.
name: outside-neighbour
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
  - {id: 1, lane: main, x_m: -428}   # 300 m upstream of Q at 12.32 s
  - {id: 2, lane: main, x_m: -548}   # 420 m upstream of Q at 12.32 s
  - {id: 3, lane: main, x_m: -608}   # 480 m upstream of Q at 12.32 s
  - {id: 4, lane: main, x_m: -668}   # 540 m upstream of Q at 12.32 s
  - {id: 5, lane: main, x_m: -728}   # 600 m upstream of Q at 12.32 s
  - {id: 6, lane: main, x_m: -788}   # 660 m upstream of Q at 12.32 s
  - {id: 7, lane: main, x_m: -848}   # 720 m upstream of Q at 12.32 s
  - {id: 8, lane: loiter, slot: 0}
requests:
  - {vehicle: 8, reinsert_after_s: 0}
