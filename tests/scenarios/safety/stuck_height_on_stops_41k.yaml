description: "41,500 lb on the lower stop, the height reading sticks but stays noisy (a wiper off its track): arming cannot see it; the lift-off fill is bounded, the spring floats without the reading moving, height_sensor vents before the vehicle gets far"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: on_stops}
duration: "30 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0.5 s", do: fault, name: height_sensor_stuck}
  - {at: "1 s", do: arm}
expect: {trip: height_sensor, action: vent, final_state: fault, pressure_max: "80 psig", true_height_max: "0 in"}
