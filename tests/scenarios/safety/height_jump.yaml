description: "The height reading jumps by 0.2 in (a connector, a forged frame): no vehicle moves that far in one period; vent at once"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "6 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: height_sensor_jump, value: "0.2 in"}
expect: {trip: height_sensor, stimulus: "2 s", within: "0.02 s", action: vent, final_state: fault}
