description: "Random-sequence finding (seed 34362, io direct, found on 4a77f91, the final code of its stop, reduced to 4 actions): 64,421 lb lifted off its stops and armed; a height_sensor_drift of 0.014 in/s from 5.5 s (the loop follows the reading: undetectable at that rate, SAFETY.md 'where the physics cannot help'); disarmed at 11.34 s, the landing goes still at 11.86 s and vents; at 12.616 s the drift fault is set again at 0.075 in/s, so the reading's offset steps back by 0.0999 in in one sample, just below the jump check's threshold (safety.height_jump, 0.1 in), and then drifts at 1.9 mm/s. The landing takes the step and the drift for a bounce seen for 40 ms and its damper opens the supply isolation valve from 12.656 s (valve at 0.7 %) while the vehicle is truly still (0.007 mm/s): invariant 7. A weakness, not physics: a step between two samples far beyond any physical speed (0.1 in in 4 ms is 635 mm/s; the fastest contact seen is ~55 mm/s) should hold the landing's damper off, or the jump check's threshold be lower; kept as a strict xfail (tests/test_random_safety.py WEAKNESS_REGRESSIONS) until then"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "64421 lb", start: on_stops}
duration: "13.656 s"
timeline:
  - {at: "1.432 s", do: arm}
  - {at: "5.460 s", do: fault, name: height_sensor_drift, value: "0.00035496909569324083 m/s"}
  - {at: "11.339 s", do: disarm}
  - {at: "12.616 s", do: fault, name: height_sensor_drift, value: "0.0019108690633964588 m/s"}
expect: {final_state: disarmed}
