# An operator service with one external ArduPlane (SITL, or a real aircraft's telemetry
# link) and simulated traffic: loiter-sitl serve scenarios/serve/sitl_arduplane.yaml
# --speedup X (the SITL's own --speedup). The plane must be flying in GUIDED
# (loiter-sitl takeoff; see "Flying ArduPlane SITL" in the README); the service joins
# it to the free slot it reaches soonest, then the operator reinserts it, or diverts
# the simulated main-lane UAVs into the other slots.
name: serve-sitl-arduplane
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
  - {id: 9, lane: main, x_m: -2600}
  - {id: 10, lane: main, x_m: -3100}
  - {id: 21, lane: loiter, slot: 3}
  - {id: 1, lane: loiter, slot: auto, source: external, connection: "tcp:127.0.0.1:5760", profile: arduplane}
