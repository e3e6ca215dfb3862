description: "Issue case 3: height commands in fault are refused (nothing adds up for the next arm); a step to the set-point bound is refused as set-height is"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: input, name: estop, value: pressed}
  - {at: "2 s", do: step, value: "0.2 in"}          # refused: in fault
  - {at: "2.1 s", do: set_height, value: "0.2 in"}  # refused: in fault
  - {at: "3 s", do: input, name: estop, value: released}
  - {at: "4 s", do: reset}
  - {at: "4.5 s", do: arm}                           # the vehicle is landing: from the stops
  - {at: "5 s", do: step, value: "0.4 in"}          # refused: beyond the set-point bound
  - {at: "5.1 s", do: set_height, value: "0.4 in"}  # refused: the same bound
expect: {trip: estop, stimulus: "1 s", within: "0.008 s", action: vent, latched_until: "4 s", final_state: armed, refused: [step, set_height]}
