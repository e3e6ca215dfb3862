description: "Issue 15 case 7: a 2e-4 in^2/s leak the loop holds within a few mil is named a leak (warning), not a valve fault, and nothing vents"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: fault, name: leak, value: "2e-4 in^2/s"}
expect: {trip: leak, action: warn, final_state: armed, trips_only: [leak]}
