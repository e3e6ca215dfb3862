description: "Random-sequence finding (seed 26806, io direct, found on 83e7d24, reduced to 5 actions): 8,000 lb armed at height, an announced fill (597 lb/s), a disarm (the vehicle lands on its lower stop), then an unannounced fill at 1,235 lb/s (beyond the stand's rating, 1.5 x 670 = 1,005 lb/s) and an arm 148 ms after its onset: the fill pushes the vented spring into its stop and it bounces on it, 20.3 mm/s while armed on 83e7d24 (invariant 2; armed contacts are judged beyond the rating too). With the lift hand-over's ramp feed-forward (control.step) 19.9 mm/s: passes, with little margin; the same timeline at the rating is armed_fill_at_rating_8000lb.yaml (16.9 mm/s)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "11.768 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "3.123 s", do: weight_rate, value: "2653.966943595324 N/s"}
  - {at: "4.898 s", do: disarm}
  - {at: "10.311 s", do: weight_ramp, rate: "5494.211529546332 N/s", to: "440697.9123125102 N", inform: false}
  - {at: "10.459 s", do: arm}
expect: {final_state: armed}
