description: "Issue 10 B: an announced drain that is not happening (-1,000 lb/s, within the bound) drives the feed-forward; the loop holds the vehicle within the stated margin (0.05 in, beyond which the announcement is dropped; measured -0.047 in), weight_change names the disagreement, bleed_capacity withdraws the exciter for a drain the nozzle could not follow; nothing vents"
config: ../../../config/sim.yaml
set: {control.feedforward: true}
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_rate, value: "-1000 lb/s"}
expect: {final_state: armed, true_height_max: "0.01 in", true_height_min: "-0.06 in", trips_include: [weight_change], trips_only: [weight_change, bleed_capacity]}
