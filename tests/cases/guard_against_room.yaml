# Traffic campaign draw 1502 (three leavers, dense traffic): the spacing guard held a UAV back
# for the slowing one ahead of it while Algorithm 2 counted on that UAV getting back to V_m; the
# two slowed each other, off the plan, and the UAV behind them (outside the room) came to
# 30.41 m of it (d_s 31.172 m) before the guard's cap on it, judged on its leader's cap of the
# frame rather than on where that leader was being taken, caught up.
name: traffic-1502
duration_s: 169
corridor:
  origin:
    lat_deg: 10.99312
    lon_deg: 23.2121
    alt_m: 342.1
  main_lane_bearing_deg: 112.053
  slots: 9
  safety_distance_m: 31.172
  speed_min_m_s: 14.32
  speed_max_m_s: 34.11
  main_lane_speed_m_s: 27.78
  slot_speed_m_s: 27.52
  transit_link_radius_m: 67.647
  patch_length_m: 516.111
  slot_phase_deg: 172.5499
vehicles:
- id: 1
  lane: main
  x_m: 46.146
- id: 2
  lane: main
  x_m: 12.981
  speed_m_s: 29.007
- id: 3
  lane: main
  x_m: -28.455
  speed_m_s: 27.276
- id: 4
  lane: main
  x_m: -74.283
- id: 5
  lane: main
  x_m: -120.14
  speed_m_s: 27.545
- id: 6
  lane: main
  x_m: -162.127
- id: 7
  lane: main
  x_m: -207.761
- id: 8
  lane: main
  x_m: -252.208
  speed_m_s: 27.896
- id: 9
  lane: main
  x_m: -292.75
  speed_m_s: 27.783
- id: 10
  lane: main
  x_m: -334.871
- id: 11
  lane: main
  x_m: -370.286
  speed_m_s: 27.089
- id: 12
  lane: main
  x_m: -416.756
- id: 13
  lane: main
  x_m: -460.263
- id: 14
  lane: main
  x_m: -497.882
- id: 15
  lane: main
  x_m: -545.388
- id: 16
  lane: main
  x_m: -591.761
- id: 17
  lane: main
  x_m: -637.423
- id: 18
  lane: main
  x_m: -684.65
  speed_m_s: 26.487
- id: 19
  lane: main
  x_m: -720.754
- id: 20
  lane: main
  x_m: -763.637
- id: 21
  lane: main
  x_m: -808.866
- id: 22
  lane: main
  x_m: -843.463
- id: 23
  lane: main
  x_m: -877.113
  speed_m_s: 28.711
- id: 24
  lane: main
  x_m: -925.837
- id: 25
  lane: main
  x_m: -959.458
  speed_m_s: 28.262
- id: 26
  lane: main
  x_m: -999.326
- id: 27
  lane: main
  x_m: -1037.086
- id: 28
  lane: main
  x_m: -1084.322
- id: 29
  lane: main
  x_m: -1122.808
- id: 30
  lane: main
  x_m: -1159.937
  speed_m_s: 26.749
- id: 31
  lane: main
  x_m: -1196.503
- id: 32
  lane: main
  x_m: -1228.725
- id: 33
  lane: main
  x_m: -1276.759
- id: 34
  lane: main
  x_m: -1316.413
- id: 35
  lane: main
  x_m: -1351.234
- id: 36
  lane: main
  x_m: -1392.877
- id: 37
  lane: main
  x_m: -1427.658
- id: 38
  lane: main
  x_m: -1476.78
- id: 39
  lane: main
  x_m: -1520.443
  speed_m_s: 28.277
- id: 40
  lane: main
  x_m: -1558.028
- id: 41
  lane: main
  x_m: -1606.494
- id: 42
  lane: main
  x_m: -1655.711
- id: 43
  lane: main
  x_m: -1694.723
- id: 44
  lane: main
  x_m: -1733.791
- id: 45
  lane: main
  x_m: -1779.19
  speed_m_s: 26.722
- id: 46
  lane: main
  x_m: -1811.626
  speed_m_s: 26.548
- id: 47
  lane: main
  x_m: -1858.542
- id: 48
  lane: main
  x_m: -1907.728
- id: 49
  lane: main
  x_m: -1955.339
- id: 50
  lane: main
  x_m: -1993.539
- id: 51
  lane: main
  x_m: -2038.961
- id: 52
  lane: main
  x_m: -2078.375
- id: 53
  lane: main
  x_m: -2125.99
- id: 54
  lane: main
  x_m: -2166.149
- id: 55
  lane: main
  x_m: -2213.469
- id: 56
  lane: main
  x_m: -2245.417
  speed_m_s: 27.851
- id: 57
  lane: main
  x_m: -2279.564
  speed_m_s: 28.458
- id: 58
  lane: main
  x_m: -2318.712
- id: 59
  lane: main
  x_m: -2360.46
  speed_m_s: 27.199
- id: 60
  lane: main
  x_m: -2409.902
- id: 61
  lane: main
  x_m: -2447.149
- id: 62
  lane: main
  x_m: -2491.135
- id: 63
  lane: main
  x_m: -2535.869
- id: 64
  lane: main
  x_m: -2579.248
- id: 65
  lane: main
  x_m: -2621.266
- id: 66
  lane: main
  x_m: -2660.637
- id: 67
  lane: main
  x_m: -2708.693
- id: 68
  lane: main
  x_m: -2749.862
- id: 69
  lane: main
  x_m: -2785.176
  speed_m_s: 28.003
- id: 70
  lane: main
  x_m: -2831.423
  speed_m_s: 28.449
- id: 71
  lane: main
  x_m: -2868.124
- id: 72
  lane: main
  x_m: -2908.545
  speed_m_s: 28.834
- id: 73
  lane: main
  x_m: -2953.187
- id: 74
  lane: main
  x_m: -2997.463
- id: 75
  lane: main
  x_m: -3033.822
- id: 76
  lane: main
  x_m: -3081.848
- id: 77
  lane: main
  x_m: -3116.362
- id: 78
  lane: main
  x_m: -3149.812
- id: 79
  lane: main
  x_m: -3188.599
- id: 80
  lane: main
  x_m: -3228.372
- id: 81
  lane: main
  x_m: -3263.49
- id: 82
  lane: main
  x_m: -3303.587
- id: 83
  lane: loiter
  slot: 2
- id: 84
  lane: loiter
  slot: 3
- id: 85
  lane: loiter
  slot: 4
- id: 86
  lane: loiter
  slot: 5
- id: 87
  lane: loiter
  slot: 7
- id: 88
  lane: loiter
  slot: 8
requests:
- vehicle: 84
  reinsert_after_s: 5.459
- vehicle: 85
  reinsert_after_s: 9.949
- vehicle: 87
  reinsert_after_s: 15.604
