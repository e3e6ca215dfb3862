description: "The neighbour of armed_fill_beyond_rating_8000lb.yaml (seed 26806) at the stand's rating: the same timeline with the unannounced fill at 1,005 lb/s (1.5 x 670 lb/s) instead of 1,235: worst armed contact 16.9 mm/s (17.6 before the lift hand-over's ramp feed-forward)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "11.768 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "3.123 s", do: weight_rate, value: "2653.966943595324 N/s"}
  - {at: "4.898 s", do: disarm}
  - {at: "10.311 s", do: weight_ramp, rate: "1005 lb/s", to: "440697.9123125102 N", inform: false}
  - {at: "10.459 s", do: arm}
expect: {final_state: armed}
