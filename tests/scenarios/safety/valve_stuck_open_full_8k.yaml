description: "A single fault: the supply valve sticks fully open at height (8,000 lb, healthy sensors). The stem is more open than the positioner model: valve_feedback names it in 56 ms (valve_open_time 40 ms), before a light vehicle reaches the travel limit (at valve_time 0.3 s the 8,000 lb vehicle struck the upper stop at 48 mm/s); the isolation valve closes, the bleed lands the vehicle slowly"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "14 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: supply_valve_stuck_open, value: 1.0}
expect: {trip: valve_feedback, stimulus: "2 s", within: "0.1 s", action: vent, final_state: fault, true_height_max: "0.25 in"}
