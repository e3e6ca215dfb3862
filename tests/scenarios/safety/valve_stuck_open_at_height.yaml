description: "The supply valve sticks 40 % open at height (41,500 lb): named, the isolation valve closes, the spring vents down below the personnel pressure within two minutes"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "150 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: supply_valve_stuck_open, value: 0.4}
expect: {trip: [valve_feedback, valve_fault], stimulus: "2 s", within: "0.6 s", action: vent, final_state: fault, pressure_max: "90 psig", final_pressure_max: "20 psig"}
