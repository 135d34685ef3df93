# The CI corridors flown by a fleet on the calibrated ArduPlane airframe (airframe:
# arduplane, sim/profiles.py: speed changes at 0.6 m/s2, 32.7 m/s top speed,
# 0.73 of the commanded lateral acceleration): V_max at most 32 m/s and the plans made
# for its 0.6 m/s2 (approach 0.48), as a scenario for such a fleet must say.
name: arduplane
seed: 20261217
draws: 200
families:
  - name: one-leaver
    weight: 1
    airframe: arduplane
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 1]
    ahead_m: 250
    behind_m: 300
  - name: two-leavers
    weight: 1
    airframe: arduplane
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [dense, packed, gap]
    leavers: [2, 2]
    leaver_spacing_s: [0, 5]
    ahead_m: 250
    behind_m: 300
  - name: diversions
    weight: 1
    airframe: arduplane
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 2]
    leaver_spacing_s: [0, 5]
    diverters: [1, 2]
    ahead_m: 250
    behind_m: 300
