description: "Random-sequence finding (seed 26022, io direct, found on 83e7d24, reduced to 4 actions): 45,685 lb at height, disarmed (vented: it sinks onto its lower stop), an unannounced fill at 960 lb/s (within the rating, 1,005 lb/s), a blow down of 3,612 lbf for 23 ms at 4.545 s sets it bouncing on its stop (a disarmed contact at 29.8 mm/s, allowed); the operator arms at 4.818 s at the top of a 0.75 mm rebound, and 74 ms later it comes down on the stop again at 22.0 mm/s while armed (invariant 2). The same run without the arm strikes at 22.8 mm/s at the same moment: the contact was already under way; the arm's fill (valve 23 %, the stem at 0.14 after 20 ms) cannot add force within 74 ms. Physics decides: a strict xfail (tests/test_random_safety.py XFAIL_REGRESSIONS)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "45685 lb", start: at_height}
duration: "5.892 s"
timeline:
  - {at: "0.622 s", do: weight_ramp, rate: "4271.496072878774 N/s", to: "440448.326846986 N", inform: false}
  - {at: "1.480 s", do: force_pulse, force: "21238.339980112763 N", duration: "0.0176 s"}
  - {at: "4.545 s", do: force_pulse, force: "16065.035742831058 N", duration: "0.0232 s"}
  - {at: "4.818 s", do: arm}
expect: {final_state: armed}
