description: "Issue 15 (controlled landing): 8,000 lb armed at height in type 1, bounced by a 960 lbf pulse, disarmed at the end of the kick (one cycle after it: the bounce envelope has not rung up yet; before the fix the landing saw it still, vented at once and the undamped bounce struck the lower stop at 20 mm/s on 8,000 lb, 42 mm/s on 100,000 lb): the landing reaction damps the bounce and the bleed lets the vehicle down; every stop contact at most 20 mm/s"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: force_pulse, force: "960 lbf", duration: "0.05 s"}
  - {at: "2.05 s", do: disarm}
expect: {final_state: disarmed, no_trips: true}
