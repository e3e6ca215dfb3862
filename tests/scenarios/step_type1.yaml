description: "Figure 10 conditions with the nominal rule: type 1, 0.1 in command step at 41,500 lb"
config: ../../config/sim.yaml
set:
  vehicle.reference_weight_fraction: 0.415   # the paper's rules evaluated at the test weight
  supply.valve.characteristic: linear        # constant valve gain: matches the linear model (PAPER_NOTES 15)
  control.gain_compensation: none
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "14 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: step, value: "0.1 in"}
