description: "Armed at height, the height reading sticks (noisy) and a drain starts: the gas law disagrees with the reading, gas_balance vents before the vehicle leaves the travel limits"
config: ../../../config/sim.yaml
set: {bleed.nozzle_coefficient: "3.2e-4 in^2/s"}
io: direct
plant: {weight: "60000 lb", start: at_height}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: height_sensor_stuck}
  - {at: "3 s", do: step, value: "0.1 in"}
expect: {trip: [gas_balance, height_sensor], stimulus: "3 s", within: "1.5 s", action: vent, final_state: fault}
