description: "A 1,000 lb/s drain (announced) with the paper's nozzle, far faster than it can follow: bleed_capacity, then the height approaches the upper stop and travel_limit lands the vehicle"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "30 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "1000 lb/s", to: "12000 lb"}
expect: {trip: travel_limit, action: land, final_state: fault}
