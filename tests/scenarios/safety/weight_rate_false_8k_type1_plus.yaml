description: "Issue 10 B, review item 4: a false 1,005 lb/s weight-rate announcement (within the bound; no weight change) at 8,000 lb in type1: the feed-forward pushes the vehicle up; the announcement is dropped before the height error exceeds the 0.05 in margin plus the stated overshoot (0.03 in; the height error is watched 0.2 s ahead at its rate), and the integrated feed-forward pressure offset goes with it"
config: ../../../config/sim.yaml
set: {control.feedforward: true}
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_rate, value: "1005 lb/s"}
expect: {final_state: armed, no_trips: true, true_height_max: "0.08 in", true_height_min: "-0.08 in"}
