description: "Random-sequence finding (seed 36224, io direct, found on 4a77f91, the final code of its stop, reduced to 3 actions): 8,000 lb armed at height; from 0.815 s the height reading drifts at -0.055 in/s (height_sensor_drift), so the loop, holding the reading, raises the vehicle at that speed toward its upper stop; no row names it: gas_balance does not trip at 8,000 lb (at 41,500 lb the same rate trips it in 1.6 s, SAFETY.md's measured block), the observer reports a leak instead (the leak warning at 8.08 s); the exciter requested at 5.09 s (2,492 lbf, 26.3 Hz) then shakes the vehicle against the stop it has reached (23.5 mm/s at 9.96 s while armed, up to 44 mm/s) until exciter_window trips at 10.24 s on the reading (which still says 'at height' plus the growing bounce). Without the exciter the vehicle meets its stop at 1.4-2.3 mm/s (no violation). A weakness, not physics: the drift detection does not hold at the lightest weight; kept as a strict xfail (tests/test_random_safety.py WEAKNESS_REGRESSIONS)"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "13.316 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "0.815 s", do: fault, name: height_sensor_drift, value: "-0.0013852474432658867 m/s"}
  - {at: "5.093 s", do: exciter, force: "11085.73051092033 N", frequency: "26.268 Hz"}
expect: {final_state: armed}
