description: "A 5,000 lb weight reduction the controller is not told about (B11 / B13)"
config: ../../config/sim.yaml
set:
  vehicle.reference_weight_fraction: 0.415
  control.gain_compensation: none
  control.feedforward: false
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "30 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "500 lb/s", to: "36500 lb", inform: false}
