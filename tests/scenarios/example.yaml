description: "The issue's example: arm, type 0 step, set height, drain, exciter, bounce, disarm"
config: ../../config/sim.yaml
set: {bleed.nozzle_coefficient: "3.2e-4 in^2/s"}
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: arm}
  - {at: "0 s", do: mode, value: type0}
  - {at: "5 s", do: step, value: "0.1 in"}
  - {at: "15 s", do: set_height, value: "0 in"}
  - {at: "16 s", do: mode, value: type1}
  - {at: "20 s", do: weight_ramp, rate: "670 lb/s", to: "30000 lb"}
  - {at: "30 s", do: exciter, force: "500 lbf", frequency: "12 Hz"}
  - {at: "32 s", do: force_pulse, force: "5000 lbf", duration: "0.05 s"}
  - {at: "34 s", do: exciter, force: "0 lbf", frequency: "12 Hz"}
  - {at: "35 s", do: disarm}
