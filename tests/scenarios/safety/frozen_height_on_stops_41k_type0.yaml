description: "Issue case 1, type 0: 41,500 lb on the lower stop, the height reading freezes (bit-identical), arm half a second later: stuck detection refuses or trips before any lift"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: on_stops}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type0}
  - {at: "0.5 s", do: fault, name: height_sensor_frozen}
  - {at: "1 s", do: arm}
expect: {trip: height_sensor, stimulus: "0.5 s", within: "0.6 s", action: vent, final_state: fault, pressure_max: "80 psig"}
