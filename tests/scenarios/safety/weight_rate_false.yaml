description: "Issue 10 B: an announced drain that is not happening (-1,000 lb/s, within the bound) drives the feed-forward; the loop holds the vehicle within the stated margin (0.05 in, beyond which — watched 0.2 s ahead at the height rate — the announcement is dropped; measured: dropped at -0.025 in, peak -0.034 in, then +0.018 in; -0.047 in and no drop before the lead), the dropped event names the disagreement (before the weight_change warning had to), bleed_capacity withdraws the exciter for a drain the nozzle could not follow; nothing vents"
config: ../../../config/sim.yaml
set: {control.feedforward: true}
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_rate, value: "-1000 lb/s"}
expect: {final_state: armed, true_height_max: "0.02 in", trips_only: [weight_change, bleed_capacity], true_height_min: "-0.05 in"}
