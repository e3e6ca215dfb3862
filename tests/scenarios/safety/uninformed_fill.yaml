description: "Issue 15 case 7: an unannounced fill (500 lb/s) the loop holds is named as a weight change, not as a pressure-sensor fault"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "30 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "500 lb/s", to: "51500 lb", inform: false}
expect: {trip: weight_change, action: warn, final_state: armed, trips_only: [weight_change]}
