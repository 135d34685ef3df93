# Two loiter UAVs in opposite slots leave one after the other: slot 0 passes D at
# 12.32 s, slot 3 half a lap later (24.89 s). The second decision counts the first UAV,
# still on its outgoing branch, at the point where it will merge.
name: two-leaving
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
  - {id: 1, lane: main, x_m: -458}   # 330 m upstream of Q at 12.32 s
  - {id: 2, lane: main, x_m: -511}   # 383 m upstream of Q at 12.32 s
  - {id: 3, lane: main, x_m: -564}   # 436 m upstream of Q at 12.32 s
  - {id: 4, lane: main, x_m: -617}   # 489 m upstream of Q at 12.32 s
  - {id: 5, lane: main, x_m: -670}   # 542 m upstream of Q at 12.32 s
  - {id: 6, lane: main, x_m: -841}   # 713 m upstream of Q at 12.32 s
  - {id: 7, lane: main, x_m: -1028}   # 900 m upstream of Q at 12.32 s
  - {id: 8, lane: main, x_m: -1138}   # 1010 m upstream of Q at 12.32 s
  - {id: 20, lane: loiter, slot: 0}
  - {id: 21, lane: loiter, slot: 3}
requests:
  - {vehicle: 20, reinsert_after_s: 0}
  - {vehicle: 21, reinsert_after_s: 0}
