# The campaign CI runs: small corridors (short laps, short runs), every traffic mode,
# one to three leavers, main-lane UAVs diverted into free slots among them, off-grid
# numbers and random bearings and origins.
name: ci
seed: 20261215
draws: 200
families:
  - name: one-leaver
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 1]
    ahead_m: 250
    behind_m: 300
  - name: two-leavers
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [dense, packed, gap]
    leavers: [2, 2]
    leaver_spacing_s: [0, 5]
    ahead_m: 250
    behind_m: 300
  - name: three-leavers
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [dense, packed, gap]
    leavers: [3, 3]
    leaver_spacing_s: [0, 5]
    ahead_m: 250
    behind_m: 300
  - name: diversions
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 2]
    leaver_spacing_s: [0, 5]
    diverters: [1, 2]
    ahead_m: 250
    behind_m: 300
