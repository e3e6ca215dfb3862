description: "Someone enters the zone at 75 psig: vent; arming with the zone breached is refused"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: input, name: personnel_zone, value: breached}
  - {at: "4 s", do: reset}                                       # refused: zone still breached
  - {at: "5 s", do: input, name: personnel_zone, value: clear}
  - {at: "6 s", do: reset}
  - {at: "7 s", do: input, name: personnel_zone, value: breached}
  - {at: "8 s", do: arm}                                         # refused: zone not clear
expect: {trip: personnel_zone, stimulus: "2 s", within: "0.008 s", action: vent, latched_until: "6 s", final_state: fault}
