description: "Potentiometer reading freezes (no flag) and a step is commanded: the valve moves, the reading does not: vent"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: fault, name: height_sensor_frozen}
  - {at: "3 s", do: step, value: "0.1 in"}
expect: {trip: height_sensor, stimulus: "3 s", within: "0.6 s", action: vent, final_state: fault}
