description: "Figure 10: type 0 at one third of the rule's G_0, 0.1 in step, valve stem with stick-slip"
config: ../../config/sim.yaml
set:
  vehicle.reference_weight_fraction: 0.415   # G_0 evaluated at the test weight (TESTS)
  control.gain_compensation: none
  control.g0_scale: 0.3333333                 # G_0 ≈ 1/3 (0.224 τ_s/τ_a − 1), PAPER_NOTES 10
  # Actuator non-ideality: the stem sticks until the positioner has moved 0.4 % of travel away
  # from it, then slips the whole band (Choudhury's S = J = 0.004). A deadband or pure backlash
  # does NOT make this loop hunt: the open bleed makes the plant self-regulating and the stem
  # just settles stuck (tests/test_closed_loop.py::test_figure10_needs_stick_slip).
  supply.valve.stiction: 0.004
  supply.valve.slip_jump: 0.004
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "80 s"
timeline:
  - {at: "0 s", do: mode, value: type0}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: step, value: "0.1 in"}
