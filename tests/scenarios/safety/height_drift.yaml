description: "The height reading drifts at 0.05 in/s: the loop follows it and moves the vehicle the other way; the gas law sees a volume change the reading does not show"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "15 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: height_sensor_drift, value: "0.05 in/s"}
expect: {trip: [gas_balance, height_sensor, force_balance, travel_limit], stimulus: "2 s", within: "8 s", final_state: fault}
