description: "Issue case 7: 85,000 -> 35,000 lb at 670 lb/s with the tested nozzle: the air cools as it expands, the nozzle falls behind; bleed_capacity (with the observer's temperature) warns while the vehicle is still in the window, before the valve shuts"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "85000 lb", start: at_height}
duration: "50 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: exciter, force: "200 lbf", frequency: "12 Hz"}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "35000 lb"}
expect: {trip: bleed_capacity, action: withdraw_exciter}
