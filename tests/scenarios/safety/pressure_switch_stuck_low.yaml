description: "The 20 psig switch sticks 'below' at 75 psig: it disagrees with the transducer; named, arming refused until both agree"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "4 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0.5 s", do: fault, name: pressure_switch_stuck_low}
  - {at: "1.5 s", do: arm}
expect: {trip: pressure_switch, stimulus: "0.5 s", within: "0.3 s", action: warn, final_state: disarmed, refused: [arm]}
