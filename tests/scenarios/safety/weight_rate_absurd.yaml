description: "Issue case 2: one absurd weight-rate command (1e5 N/s) is refused naming its bound; a legitimate rate is cleared by the trip, the disarm and the reset, and a re-arm opens nothing"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: weight_rate, value: "100000 N/s"}     # refused: beyond the bound
  - {at: "2 s", do: weight_rate, value: "-500 lb/s"}      # accepted
  - {at: "3 s", do: input, name: estop, value: pressed}   # trip: the rate is cleared
  - {at: "4 s", do: input, name: estop, value: released}
  - {at: "5 s", do: reset}
  - {at: "6 s", do: arm}
expect: {trip: estop, stimulus: "3 s", within: "0.008 s", action: vent, latched_until: "5 s", final_state: armed, refused: [weight_rate]}
