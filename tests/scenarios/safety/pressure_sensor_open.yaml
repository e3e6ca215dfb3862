description: "Spring transducer open wire while controlling: vent (the personnel limit can no longer be proven)"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: fault, name: pressure_sensor_open}
  - {at: "5 s", do: clear_fault, name: pressure_sensor_open}
  - {at: "6 s", do: reset}
expect: {trip: pressure_sensor, stimulus: "3 s", within: "0.016 s", action: vent, latched_until: "6 s", final_state: disarmed}
