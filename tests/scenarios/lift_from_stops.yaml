description: "Arm with 100,000 lb resting on the lower stop and lift to design height (type 1)"
config: ../../config/sim.yaml
io: direct
plant: {weight: "100000 lb", start: on_stops}
duration: "70 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "1 s", do: arm}
