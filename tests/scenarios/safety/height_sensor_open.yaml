description: "Potentiometer wiper opens while controlling: vent within a few cycles; reset after repair"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: fault, name: height_sensor_open}
  - {at: "4 s", do: reset}                      # refused: still open
  - {at: "5 s", do: clear_fault, name: height_sensor_open}
  - {at: "6 s", do: reset}
expect: {trip: height_sensor, stimulus: "3 s", within: "0.016 s", action: vent, latched_until: "6 s", final_state: disarmed}
