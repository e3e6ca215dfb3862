description: "Issue 15 case 2: 41,500 lb bouncing on the sealed spring after a 5,000 lbf pulse; type 1 is entered at the top of the bounce: the set-point starts at the bounce's centre, so entering control never adds to the excursion"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: sealed}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: force_pulse, force: "5000 lbf", duration: "0.05 s"}
  - {at: "2.16 s", do: mode, value: type1}
expect: {final_state: armed, no_trips: true}
