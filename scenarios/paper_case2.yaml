# The paper's Case 2 (SPEC section 7): no gap fits; the main-lane UAVs make room (h = 5).
# Main-lane positions are 308 m further upstream at t = 0 than at the decision (12.32 s):
# x(0) = 180 - 308 - d for d = 340, 420, 500, 580, 675, 730 m upstream of Q.
name: paper-case-2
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
  - {id: 1, lane: main, x_m: -468}
  - {id: 2, lane: main, x_m: -548}
  - {id: 3, lane: main, x_m: -628}
  - {id: 4, lane: main, x_m: -708}
  - {id: 5, lane: main, x_m: -803}
  - {id: 6, lane: main, x_m: -858}
  - {id: 7, lane: loiter, slot: 0}
requests:
  - {vehicle: 7, reinsert_after_s: 0}
