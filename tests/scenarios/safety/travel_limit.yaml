description: "A drain far faster than the nozzle can follow: bleed_capacity, then the height approaches the upper stop and travel_limit vents"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "3000 lb/s", to: "12000 lb"}
expect: {trip: travel_limit, action: vent, final_state: fault}
