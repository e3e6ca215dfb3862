description: "Random-sequence finding (seed 25216, io direct, found on b99e210, reduced to 4 actions): 8,704 lb on its stops, armed, disarmed, re-armed; 3.46 s after the re-arm the lift-off is floating the vehicle off its lower stop (1 mm above it, rising at 10 mm/s, valve at 6 %) when a blow up of 1,254 lbf for 12.7 ms (a velocity change of 17.9 mm/s, the generator's bound) throws it to 27.5 mm/s. The loop takes over at 0.45 in below H (bumplessly, set-point at the measured height), closes the valve against the rise (to 0.6 %), and the vehicle, risen to 0.365 in below H, falls back onto its stop at 22.3 mm/s while armed (then 20.7 mm/s; invariant 2). Not physics: a floor of the lift programme's float flow within 0.1 in of the stop (below the target) passes it with no contact, but that floor destabilises the lift loop (the 8,000 lb type 1 lift from the stops relay-oscillates at the floor's edge into travel_limit; ramped over the band, the 41,500 and 100,000 lb type 1 lifts do). A weakness of the loop near the lower stop after the hand-over (a strict xfail in WEAKNESS_REGRESSIONS until fixed): the set-point now leaves the stop band ramping at lift_rise_speed with the ramp's air fed forward, so the flow stays the lift's float flow across the hand-over and the vehicle's centre keeps rising (control.step): no contact, lowest 0.451 in below H after the hand-over"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "38717.170615165196 N", start: on_stops}
duration: "14.788 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "4.048 s", do: disarm}
  - {at: "10.030 s", do: arm}
  - {at: "13.488 s", do: force_pulse, force: "5580.1392882563405 N", duration: "0.0127 s"}
expect: {final_state: armed}
