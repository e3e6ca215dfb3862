description: "100,000 lb on its stops, zone clear: arm and lift to design height without touching the upper stop and without a trip (weight unknown: the float phase finds it)"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "100000 lb", start: on_stops}
duration: "70 s"
timeline:
  - {at: "0 s", do: input, name: personnel_zone, value: clear}
  - {at: "0 s", do: mode, value: type1}
  - {at: "1 s", do: arm}
  - {at: "60 s", do: exciter_request}
expect: {final_state: armed, no_trips: true}
