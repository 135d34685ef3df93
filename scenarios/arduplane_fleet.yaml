# The paper's Case 1 corridor flown by a fleet on the calibrated ArduPlane airframe
# (sim/profiles.py: the default ArduPlane SITL airframe as benchmarks/response.py
# measured it): it changes speed at 0.6 m/s2, tops out at 32.7 m/s and turns
# with 0.73 of the lateral acceleration it is asked for. The plans must be ones it can
# fly: V_max under its top speed, speed changes planned at its rate (the scenario is
# refused otherwise), and approaches at 0.8 of it, as the simulator's own airframe is
# planned (3 and 2.4 m/s2).
name: arduplane-fleet
duration_s: 120
airframe: arduplane
corridor:
  origin: {lat_deg: 21.25, lon_deg: 81.63, alt_m: 100}
  main_lane_bearing_deg: 90
  slots: 6
  safety_distance_m: 50
  speed_min_m_s: 15
  speed_max_m_s: 32
  main_lane_speed_m_s: 25
  slot_speed_m_s: 25
  transit_link_radius_m: 80
  patch_length_m: 420
  slot_phase_deg: 183.53
vehicles:
  - {id: 1, lane: main, x_m: -458}
  - {id: 2, lane: main, x_m: -511}
  - {id: 3, lane: main, x_m: -564}
  - {id: 4, lane: main, x_m: -617}
  - {id: 5, lane: main, x_m: -670}
  - {id: 6, lane: main, x_m: -841}
  - {id: 7, lane: loiter, slot: 0}
requests:
  - {vehicle: 7, reinsert_after_s: 0}
guidance:
  accel_m_s2: 0.6
  approach_accel_m_s2: 0.48
