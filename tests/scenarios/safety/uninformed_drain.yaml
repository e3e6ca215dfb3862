description: "Issue 15 case 7: an unannounced 1,500 lb/s drain the loop holds is named as a weight change (with its estimated rate), not as a pressure-sensor fault"
config: ../../../config/sim.yaml
set: {bleed.nozzle_coefficient: "6e-4 in^2/s"}
io: direct
plant: {weight: "60000 lb", start: at_height}
duration: "30 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "1500 lb/s", to: "30000 lb", inform: false}
expect: {trip: weight_change, action: warn, final_state: armed, trips_only: [weight_change]}
