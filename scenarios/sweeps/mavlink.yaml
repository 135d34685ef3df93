# The same families as traffic.yaml, 500 draws, for full MAVLink lockstep:
#   loiter-sitl sweep scenarios/sweeps/mavlink.yaml --mavlink
name: mavlink
seed: 10
draws: 500
families:
  - name: one-leaver
    weight: 1
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 1]
  - name: two-leavers
    weight: 2
    traffic: [sparse, dense, packed, gap]
    leavers: [2, 2]
    leaver_spacing_s: [0, 6]
  - name: three-leavers
    weight: 2
    traffic: [sparse, dense, packed, gap]
    leavers: [3, 3]
    leaver_spacing_s: [0, 6]
