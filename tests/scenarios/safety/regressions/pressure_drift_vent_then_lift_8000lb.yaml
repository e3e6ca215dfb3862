description: "Random-sequence finding (seed 21320, io direct, reduced from 25 actions to 4): 8,000 lb at height, disarmed; the spring-pressure reading drifts up 13,280 Pa/s. gas_balance vents 0.48 s in, but the weight estimate kept following the drifting reading while the vented vehicle sank for 5 s, to 12,400 lb. After the drift clears, reset and arm, the lift-off filled for that weight, past the float point of 8,000 lb, at 20-30 % valve: the vehicle left the stop at 30 mm/s, fell back and struck the lower stop at up to 37.6 mm/s while armed. The weight no longer learns from readings a trip found wrong (Estimators.distrust_weight): the lift fills for the weight known before the trip and lifts at lift_rise_speed"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "30 s"
timeline:
  - {at: "1.146 s", do: fault, name: pressure_sensor_drift, value: "13280 Pa/s"}
  - {at: "6.648 s", do: clear_fault, name: pressure_sensor_drift}
  - {at: "10.977 s", do: reset}
  - {at: "12.556 s", do: arm}
expect: {trip: gas_balance, stimulus: "1.146 s", within: "1 s", action: vent, latched_until: "10.977 s", final_state: armed, true_height_min: "-0.51 in"}
