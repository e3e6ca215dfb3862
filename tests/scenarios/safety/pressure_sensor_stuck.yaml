description: "The spring transducer sticks at its present value (with its noise) and a drain starts: the gas law and the force balance disagree with it; vent"
config: ../../../config/sim.yaml
set: {bleed.nozzle_coefficient: "3.2e-4 in^2/s"}
io: direct
plant: {weight: "60000 lb", start: at_height}
duration: "15 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: pressure_sensor_stuck, value: "108.7 psig"}
  - {at: "3 s", do: weight_ramp, rate: "670 lb/s", to: "50000 lb"}
expect: {trip: [gas_balance, force_balance, pressure_sensor], stimulus: "3 s", within: "3 s", action: vent, final_state: fault}
