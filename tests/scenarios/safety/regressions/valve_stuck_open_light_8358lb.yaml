description: "Random-sequence finding (the lost session's seed 2556, re-derived on today's main): 8,358 lb armed in type 1 at height, the height reading stuck, then the supply valve sticks 84 % open. With only the 0.3 s valve_tolerance rule the vehicle struck the upper stop at 143 mm/s 0.24 s after the fault (a healthy reading did no better). The stem far more open than the positioner model now trips valve_feedback after valve_open_time (40 ms): vented at +56 ms, peak 2.8 mm above H, no contact"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8358 lb", start: at_height}
duration: "3 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "0.5 s", do: fault, name: height_sensor_stuck}
  - {at: "1 s", do: fault, name: supply_valve_stuck_open, value: 0.84}
expect: {trip: valve_feedback, stimulus: "1 s", within: "0.08 s", action: vent, final_state: fault, true_height_max: "0.15 in"}
