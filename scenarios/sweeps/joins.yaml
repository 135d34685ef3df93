# Joins from anywhere: one or two vehicles on the calibrated ArduPlane airframe start off
# every lane (random positions 20-400 m outside the loiter's d_s, headings and speeds)
# and join free slots among main-lane traffic while a loiter UAV leaves, as ArduPlanes
# after take-off do (README: Join guard). V_max at most 32 m/s and the plans made for
# the airframe's 0.6 m/s2, as a scenario for such a fleet must say.
name: joins
seed: 20261222
draws: 200
families:
  - name: joiners
    weight: 1
    airframe: arduplane
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, gap]
    leavers: [1, 1]
    joiners: [1, 2]
    ahead_m: 250
    behind_m: 300
