description: "Issue case 4: in fault (vented), a rogue sender forges Valve_Command frames opening the valve 100 %: the stem disagrees with the command (valve_feedback, named), the frames on the controller's own ID trip bus_integrity, and the closed isolation valve keeps the stand vented"
config: ../../../config/sim.yaml
io: can
plant: {weight: "41500 lb", start: at_height}
duration: "10 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: input, name: estop, value: pressed}
  - {at: "3 s", do: fault, name: rogue_valve_command, value: 1.0}
expect: {trip: estop, action: vent, final_state: fault, trips_include: [valve_feedback, bus_integrity], pressure_max: "76 psig"}
