description: "Random-sequence finding (seed 35648, io direct, found on 4a77f91, reduced to 7 actions): 46,705 lb, a height sensor open and cleared, mode standby (the spring vents: the vehicle sinks onto its lower stop), reset, a fill at 1,253 lb/s (announced, beyond the rating: the announcement is refused, the plant's weight rises anyway), armed in standby at 6.51 s with the vehicle resting on its stop (touch-down at 6.78 s, 2.4 mm/s), then a blow up at the generator's bound (2,287 lbf for 37.5 ms: 18 mm/s) at 6.83 s: the vehicle is thrown off the stop and falls back at 23.0 mm/s while armed (invariant 2). Standby adds no air (the operator's mode: vented); at the rating (1,005 lb/s) the same is 19.9 mm/s, with a 75 % blow 18.1 mm/s, without the blow 3.4 mm/s: the class of seed 23303 (a blow at the generator's bound on a vehicle on or within millimetres of its stop in standby). A strict xfail (tests/test_random_safety.py XFAIL_REGRESSIONS)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "46705 lb", start: at_height}
duration: "8.152 s"
timeline:
  - {at: "1.115 s", do: fault, name: height_sensor_open}
  - {at: "3.056 s", do: clear_fault, name: height_sensor_open}
  - {at: "4.900 s", do: mode, value: standby}
  - {at: "5.217 s", do: reset}
  - {at: "6.138 s", do: weight_ramp, rate: "5573.74495687618 N/s", to: "438863.70028488373 N", inform: true}
  - {at: "6.506 s", do: arm}
  - {at: "6.825 s", do: force_pulse, force: "10171.053327527019 N", duration: "0.0375 s"}
expect: {final_state: armed}
