# The acceptance families of issue 9: random feasible corridors (N 4-10, d_s 30-80 m,
# speeds off any grid), main-lane traffic from sparse to packed at d_s + 0.5 m, with
# one large gap or none, reaching well ahead of and behind the patch, one to three
# loiter UAVs requested at once or a few seconds apart, a fifth of the main-lane UAVs
# starting up to 1.5 m/s off V_m, random origins and bearings.
name: traffic
seed: 9
draws: 10000
families:
  - name: one-leaver-sparse
    weight: 1
    traffic: [sparse]
    leavers: [1, 1]
  - name: one-leaver-dense
    weight: 1
    traffic: [dense, packed, gap]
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
  - name: diversions
    weight: 2
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 3]
    leaver_spacing_s: [0, 6]
    diverters: [1, 3]
