description: "step_type1.yaml through catalogue CANopen modules (config/sim-canopen.yaml): type 1, 0.1 in step at 41,500 lb"
config: ../../config/sim-canopen.yaml
set:
  vehicle.reference_weight_fraction: 0.415
  supply.valve.characteristic: linear
  control.gain_compensation: none
io: can
plant: {weight: "41500 lb", start: at_height}
duration: "14 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: step, value: "0.1 in"}
