description: "The paper's tested nozzle (15e-5 in^2/s), 670 lb/s drain from 80,000 lb with the exciter on: bleed_capacity withdraws the exciter before the window is left"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "80000 lb", start: at_height}
duration: "100 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: exciter, force: "200 lbf", frequency: "12 Hz"}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "20000 lb"}
expect: {trip: bleed_capacity, action: withdraw_exciter, final_state: fault}
