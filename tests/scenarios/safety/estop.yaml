description: "E-stop pressed while controlling with the exciter on: vent at once, latched until released and reset"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: exciter, force: "200 lbf", frequency: "12 Hz"}
  - {at: "3 s", do: input, name: estop, value: pressed}
  - {at: "5 s", do: arm}                                   # refused: in fault, E-stop pressed
  - {at: "6 s", do: reset}                                 # refused: estop still active
  - {at: "7 s", do: input, name: estop, value: released}   # released: still latched
  - {at: "8 s", do: reset}                                 # accepted: disarmed, nothing moves
  - {at: "10 s", do: arm}                                  # the operator arms again
expect: {trip: estop, stimulus: "3 s", within: "0.008 s", action: vent, latched_until: "8 s", final_state: armed}
