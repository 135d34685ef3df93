# A diversion mixed with a reinsertion: the paper's corridor; UAV 21 leaves slot 0 at
# its first pass of D, while main-lane UAV 10, far upstream, is diverted into a free
# slot (off the main lane at E, the incoming link and lane, onto the circle at I as the
# slot passes), verified in 2-D against the whole fleet plan. UAV 8, 53 m ahead of 9,
# is asked too and refused at every try until it is too close to E: turning off at E,
# it would have 9 within d_s + buffer.
name: divert
duration_s: 140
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
  - {id: 1, lane: main, x_m: -458}
  - {id: 2, lane: main, x_m: -511}
  - {id: 3, lane: main, x_m: -564}
  - {id: 4, lane: main, x_m: -617}
  - {id: 5, lane: main, x_m: -670}
  - {id: 6, lane: main, x_m: -841}
  - {id: 8, lane: main, x_m: -1500}
  - {id: 9, lane: main, x_m: -1553}
  - {id: 10, lane: main, x_m: -2100}
  - {id: 21, lane: loiter, slot: 0}
  - {id: 22, lane: loiter, slot: 2}
  - {id: 23, lane: loiter, slot: 4}
requests:
  - {vehicle: 21, reinsert_after_s: 0}
  - {vehicle: 8, divert_after_s: 4}
  - {vehicle: 10, divert_after_s: 6}
