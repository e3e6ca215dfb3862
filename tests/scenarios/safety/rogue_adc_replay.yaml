description: "Issue case 4: a rogue sender replays the ADC frames it saw a second ago: every replay is an alive-counter jump, bus_integrity vents"
config: ../../../config/sim.yaml
io: can
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: rogue_adc_replay, value: "1 s"}
expect: {trip: bus_integrity, stimulus: "3 s", within: "0.5 s", action: vent, final_state: fault}
