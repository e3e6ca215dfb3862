description: "The control loop stalls for 150 ms while armed: loop_overrun vents on the first cycle after it (through CAN the nodes' own 20 ms watchdogs have vented already)"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "3 s", do: stall, duration: "150 ms"}
  - {at: "5 s", do: reset}                     # accepted: the gap is over, outputs vented
  - {at: "6 s", do: arm}
expect: {trip: loop_overrun, stimulus: "3 s", within: "0.158 s", action: vent, latched_until: "5 s", final_state: armed}
