description: "The valve stem sticks, then a step up is commanded: the stem does not follow its command; named within its bound, isolation valve closed, vent"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: fault, name: valve_stuck}
  - {at: "3 s", do: step, value: "0.1 in"}
expect: {trip: [valve_fault, valve_feedback], stimulus: "3 s", within: "1.0 s", action: vent, final_state: fault}
