description: "Random-sequence finding (seed 23723, io can, reduced to 3 actions): 60,670 lb armed at height, mode standby (the spring vents; travel_limit lands the vehicle at 30.6 s and the landing, finding it still, vents). At 35.5 s a rogue sender forges the ADC frames in sequence (rogue_adc_tracking) with a height 0.07 in below H: the reading jumps 0.43 in off the stop, the landing took it for a bounce and opened the supply isolation valve and the control valve (3.7 %) to damp it for 8 ms, until height_sensor tripped on the jump (invariant 7: the isolation valve open in fault). A landing in fault that has vented now stays vented until the reset"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "60670 lb", start: at_height}
duration: "36.5 s"
timeline:
  - {at: "0 s", do: arm}
  - {at: "24.48 s", do: mode, value: standby}
  - {at: "35.512 s", do: fault, name: rogue_adc_tracking, value: "-0.001789 m"}
expect: {final_state: fault, trips_include: [travel_limit, height_sensor, bus_integrity]}
