# Faults sweep draw 126 of seed 1220 (30 % loss, 0-200 ms jitter each way): two leavers
# merging 1 s apart, the second closing at 11 m/s with each one's speed change landing
# late, came 2.3 m under d_s against a 2 m buffer; plans now allow for the command latency.
# flown through faults: loiter-sitl run FILE --loopback --faults up.loss=0.3,up.jitter_ms=200,down.loss=0.3,down.jitter_ms=200,seed=1220003786
name: faults-s1220-126
duration_s: 105
corridor:
  origin:
    lat_deg: -41.93462
    lon_deg: -24.95718
    alt_m: 14.8
  main_lane_bearing_deg: 233.998
  slots: 6
  safety_distance_m: 30.878
  speed_min_m_s: 19.9
  speed_max_m_s: 40.86
  main_lane_speed_m_s: 32.73
  slot_speed_m_s: 33.06
  transit_link_radius_m: 81.876
  patch_length_m: 419.317
  slot_phase_deg: 23.0944
vehicles:
- id: 1
  lane: main
  x_m: -326.176
- id: 2
  lane: main
  x_m: -363.148
- id: 3
  lane: main
  x_m: -404.102
- id: 4
  lane: main
  x_m: -437.838
  speed_m_s: 33.385
- id: 5
  lane: main
  x_m: -472.424
- id: 6
  lane: main
  x_m: -505.079
- id: 7
  lane: main
  x_m: -554.323
- id: 8
  lane: main
  x_m: -594.374
- id: 9
  lane: main
  x_m: -641.341
- id: 10
  lane: main
  x_m: -679.848
- id: 11
  lane: main
  x_m: -729.218
- id: 12
  lane: main
  x_m: -762.808
- id: 13
  lane: main
  x_m: -811.116
- id: 14
  lane: main
  x_m: -847.623
- id: 15
  lane: main
  x_m: -896.936
- id: 16
  lane: main
  x_m: -928.471
- id: 17
  lane: main
  x_m: -964.488
- id: 18
  lane: main
  x_m: -1011.544
- id: 19
  lane: main
  x_m: -1049.012
- id: 20
  lane: main
  x_m: -1088.255
  speed_m_s: 34.041
- id: 21
  lane: main
  x_m: -1125.397
- id: 22
  lane: main
  x_m: -1172.357
- id: 23
  lane: main
  x_m: -1213.139
- id: 24
  lane: main
  x_m: -1256.832
- id: 25
  lane: main
  x_m: -1295.101
- id: 26
  lane: main
  x_m: -1440.669
- id: 27
  lane: main
  x_m: -1473.057
- id: 28
  lane: main
  x_m: -1515.121
- id: 29
  lane: main
  x_m: -1548.521
- id: 30
  lane: main
  x_m: -1597.631
  speed_m_s: 32.866
- id: 31
  lane: main
  x_m: -1636.446
  speed_m_s: 33.106
- id: 32
  lane: main
  x_m: -1682.749
- id: 33
  lane: main
  x_m: -1719.599
  speed_m_s: 31.28
- id: 34
  lane: main
  x_m: -1755.439
- id: 35
  lane: main
  x_m: -1789.473
- id: 36
  lane: main
  x_m: -1838.357
  speed_m_s: 32.617
- id: 37
  lane: main
  x_m: -1887.594
- id: 38
  lane: main
  x_m: -1930.942
  speed_m_s: 32.881
- id: 39
  lane: main
  x_m: -1972.867
- id: 40
  lane: main
  x_m: -2008.158
- id: 41
  lane: main
  x_m: -2046.577
- id: 42
  lane: main
  x_m: -2083.245
- id: 43
  lane: main
  x_m: -2126.143
- id: 44
  lane: main
  x_m: -2162.167
- id: 45
  lane: loiter
  slot: 0
- id: 46
  lane: loiter
  slot: 3
- id: 47
  lane: loiter
  slot: 4
- id: 48
  lane: loiter
  slot: 5
requests:
- vehicle: 45
  reinsert_after_s: 9.238
- vehicle: 46
  reinsert_after_s: 14.115
