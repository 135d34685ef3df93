# Faults sweep draw 288 (30 % loss, 0-200 ms jitter each way): an ahead UAV of a room, told
# V_max, went on speeding up toward the UAV in front of it until the spacing guard's cap
# reached it; the guard took it to hold its speed meanwhile. 33.67 m (d_s 35.754 m).
# flown through faults: loiter-sitl run FILE --loopback --faults up.loss=0.3,up.jitter_ms=200,down.loss=0.3,down.jitter_ms=200,seed=20261276783936
name: faults-288
duration_s: 141
corridor:
  origin:
    lat_deg: -57.52831
    lon_deg: 175.95934
    alt_m: 324.2
  main_lane_bearing_deg: 350.076
  slots: 6
  safety_distance_m: 35.754
  speed_min_m_s: 17.2
  speed_max_m_s: 33.05
  main_lane_speed_m_s: 22.8
  slot_speed_m_s: 23.78
  transit_link_radius_m: 85.24
  patch_length_m: 354.788
  slot_phase_deg: 102.444
vehicles:
- id: 1
  lane: main
  x_m: -387.437
  speed_m_s: 21.84
- id: 2
  lane: main
  x_m: -425.881
- id: 3
  lane: main
  x_m: -472.567
- id: 4
  lane: main
  x_m: -520.895
- id: 5
  lane: main
  x_m: -567.771
- id: 6
  lane: main
  x_m: -612.673
  speed_m_s: 21.987
- id: 7
  lane: main
  x_m: -662.701
- id: 8
  lane: main
  x_m: -716.816
- id: 9
  lane: main
  x_m: -764.692
- id: 10
  lane: main
  x_m: -801.235
- id: 11
  lane: main
  x_m: -844.402
- id: 12
  lane: main
  x_m: -882.651
- id: 13
  lane: main
  x_m: -923.356
  speed_m_s: 21.564
- id: 14
  lane: main
  x_m: -973.166
- id: 15
  lane: main
  x_m: -1025.492
- id: 16
  lane: main
  x_m: -1073.411
- id: 17
  lane: main
  x_m: -1123.481
- id: 18
  lane: main
  x_m: -1159.821
- id: 19
  lane: main
  x_m: -1200.302
- id: 20
  lane: main
  x_m: -1241.1
- id: 21
  lane: main
  x_m: -1296.124
- id: 22
  lane: main
  x_m: -1346.507
- id: 23
  lane: main
  x_m: -1397.37
- id: 24
  lane: main
  x_m: -1437.406
- id: 25
  lane: main
  x_m: -1476.067
- id: 26
  lane: main
  x_m: -1530.566
- id: 27
  lane: main
  x_m: -1567.552
- id: 28
  lane: main
  x_m: -1605.989
  speed_m_s: 22.907
- id: 29
  lane: main
  x_m: -1655.051
- id: 30
  lane: main
  x_m: -1702.373
- id: 31
  lane: main
  x_m: -1756.582
- id: 32
  lane: main
  x_m: -1793.183
- id: 33
  lane: main
  x_m: -1835.524
- id: 34
  lane: main
  x_m: -1877.534
- id: 35
  lane: main
  x_m: -1922.584
- id: 36
  lane: main
  x_m: -1962.237
- id: 37
  lane: main
  x_m: -2007.516
- id: 38
  lane: main
  x_m: -2044.88
- id: 39
  lane: main
  x_m: -2086.135
  speed_m_s: 23.985
- id: 40
  lane: main
  x_m: -2137.329
- id: 41
  lane: main
  x_m: -2178.226
- id: 42
  lane: main
  x_m: -2228.218
- id: 43
  lane: loiter
  slot: 0
- id: 44
  lane: loiter
  slot: 1
- id: 45
  lane: loiter
  slot: 3
requests:
- vehicle: 43
  reinsert_after_s: 16.55
- vehicle: 44
  reinsert_after_s: 21.547
