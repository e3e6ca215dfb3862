description: "Figure 9: bounce the vehicle on the sealed spring and read the damped natural frequency"
config: ../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: mode, value: sealed}
  - {at: "1.5 s", do: force_pulse, force: "2000 lbf", duration: "0.02 s"}
