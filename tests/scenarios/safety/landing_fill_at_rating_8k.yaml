description: "The landing after a disarm under an unannounced fill at the stand's rating (max_weight_rate_factor × max_drain_rate = 1,005 lb/s) on the lightest vehicle, 8,000 lb (the softest spring): armed at height, disarmed at 6.794 s, the fill from 12.25 s with the vehicle a few mm above its lower stop (the worst of 25 onsets from 7 to 13 s). The vented spring alone keeps every touch-down of the landing under 20 mm/s (18.6 mm/s), so the invariant judges it; beyond the rating it does not (regressions/landing_fill_beyond_rating_11129lb.yaml)"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "14 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "6.794 s", do: disarm}
  - {at: "12.25 s", do: weight_ramp, rate: "1005 lb/s", to: "83146 lb", inform: false}
expect: {no_trips: true, final_state: disarmed, true_height_min: "-0.51 in"}
