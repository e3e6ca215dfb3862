description: "Random-sequence finding (seed 24757, io can, found on b99e210, reduced to 3 actions): 8,000 lb on its stops, armed; a false announced drain of 285 lb/s (the plant's weight does not change) while the lift-off fills; when the vehicle floats off the stop at 4.4 s the loop takes over and its feed-forward shuts the valve, the vehicle falls back onto the stop (7.9 mm/s) and bounces on it; a sudden leak of 2.7 K_N then sets it down at 23.2 mm/s while armed (invariant 2). Not physics: the float-flow floor within 0.1 in of the stop (see liftoff_blow_up_fall_back_8704lb) passes it with no contact (ramped over the band: 13.0 and 14.5 mm/s), at the same cost to the lift loop. A weakness of the loop near the lower stop after the hand-over (a strict xfail until fixed): the float flow is now kept as the set-point ramp's feed-forward and an announced drain is not fed forward until the set-point is 0.1 in clear of the on-stop band (control.step): no contact, lowest 0.473 in below H after the hand-over"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "35585.772922084005 N", start: on_stops}
duration: "5.972 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "0.465 s", do: weight_rate, value: "-1267.3339722839855 N/s"}
  - {at: "4.737 s", do: fault, name: leak, value: "2.7322116548612163e-07 m^2/s"}
expect: {final_state: armed}
