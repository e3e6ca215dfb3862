description: "Drain 80,000 -> 20,000 lb at 670 lb/s, type 1, nozzle sized by (A1) with 25 % margin"
config: ../../config/sim.yaml
set:
  bleed.nozzle_coefficient: "2.68e-4 in^2/s"   # (A1): 2.14e-4 in^2/s at 20,000 lb, x 1.25
  control.feedforward: false                 # the paper's analog type 1
io: direct
plant: {weight: "80000 lb", start: at_height}
duration: "110 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "20000 lb"}
