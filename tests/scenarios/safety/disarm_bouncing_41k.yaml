description: "Issue 15 (controlled landing): 41,500 lb armed at height in type 0, bounced by a 4980 lbf pulse, disarmed near the top of the bounce: the landing reaction damps the bounce and the bleed lets the vehicle down; every stop contact at most 20 mm/s"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type0}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: force_pulse, force: "4980 lbf", duration: "0.05 s"}
  - {at: "2.16 s", do: disarm}
expect: {final_state: disarmed, no_trips: true}
