description: "Disarmed at 41,500 lb, the supply isolation valve sticks open (its feedback reads open against a command to close): isolation_feedback names it, arming is refused while it holds"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "5 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: disarm}
  - {at: "2 s", do: fault, name: isolation_stuck_open}
  - {at: "3.5 s", do: arm}
expect: {trip: isolation_feedback, stimulus: "2 s", within: "0.5 s", action: vent, refused: [arm]}
