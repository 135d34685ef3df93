# An operator service configuration (loiter-sitl serve): the paper's corridor, four
# loiter UAVs waiting in slots 0, 2, 3 and 5 (1 and 4 free), and main-lane traffic in
# pairs 53 m apart, then two UAVs far upstream with room to be diverted. No duration
# and no requests: the service runs until stopped, and the operator reinserts and
# diverts UAVs (web page or HTTP API).
name: serve-sim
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
vehicles:
  - {id: 1, lane: main, x_m: -300}
  - {id: 2, lane: main, x_m: -353}
  - {id: 3, lane: main, x_m: -406}
  - {id: 4, lane: main, x_m: -640}
  - {id: 5, lane: main, x_m: -693}
  - {id: 6, lane: main, x_m: -1000}
  - {id: 7, lane: main, x_m: -1053}
  - {id: 8, lane: main, x_m: -1300}
  - {id: 9, lane: main, x_m: -2000}
  - {id: 10, lane: main, x_m: -2600}
  - {id: 11, lane: loiter, slot: 0}
  - {id: 12, lane: loiter, slot: 2}
  - {id: 13, lane: loiter, slot: 3}
  - {id: 14, lane: loiter, slot: 5}
