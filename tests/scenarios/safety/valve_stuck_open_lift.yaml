description: "Issue 15 case 4: the supply valve sticks 40 % open during lift-off at 41,500 lb: the stem disagrees with its command, named within its bound; the isolation valve closes the supply, the bleed vents; no fast stop contact, no pressure beyond what the weight needs plus a margin"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: on_stops}
duration: "60 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "1 s", do: arm}
  - {at: "3 s", do: fault, name: supply_valve_stuck_open, value: 0.4}
expect: {trip: [valve_feedback, valve_fault], stimulus: "3 s", within: "0.6 s", action: vent, final_state: fault, pressure_max: "90 psig"}
