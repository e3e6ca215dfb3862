description: "The worst case of the valve_stuck_open_light_8358lb finding: the lightest vehicle (8,000 lb) armed in type 1 at height, healthy readings, the supply valve sticks fully open. valve_feedback (stem far more open than the positioner model for valve_open_time, 40 ms) vents at +56 ms; peak 2.9 mm above H, no stop contact (with the 0.3 s rule alone the vehicle reached the upper stop)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "3 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: fault, name: supply_valve_stuck_open, value: 1.0}
expect: {trip: valve_feedback, stimulus: "1 s", within: "0.08 s", action: vent, final_state: fault, true_height_max: "0.15 in"}
