# Lossy links: the CI corridors flown through a radio's faults each way (over loopback
# transports, or UDP with --mavlink): 30 % loss with 0-200 ms jitter, and 10 % loss with
# duplicates and reordering. Each draw's fault seed is its own. A station behind such a
# link may reach a vehicle only after lost frames: no pair starts closing faster than it
# could be stopped from that late (reaction_s).
name: faults
seed: 20261216
draws: 300
families:
  - name: loss-and-jitter
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [sparse, dense, packed, gap]
    leavers: [1, 2]
    leaver_spacing_s: [0, 5]
    ahead_m: 250
    behind_m: 300
    faults: loss=0.3,jitter_ms=200
    reaction_s: 1.0
  - name: duplicates-and-reordering
    weight: 1
    slots: [4, 6]
    safety_distance_m: [30, 50]
    patch_length_m: [280, 420]
    traffic: [dense, packed, gap]
    leavers: [1, 2]
    leaver_spacing_s: [0, 5]
    ahead_m: 250
    behind_m: 300
    faults: loss=0.1,duplicate=0.05,reorder=0.1,delay_ms=20,jitter_ms=50
    reaction_s: 0.5
