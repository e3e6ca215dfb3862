description: "Random-sequence finding (seed 20899 through CAN, reduced to 5 actions; the same through direct): 27,668 lb armed in type 1, an exciter set to 772 lbf at 1.792 Hz (0.9 % above this weight's f_n, 1.776 Hz; exciter_window withdraws it at +0.18 s), a slow height drift (0.0133 in/s, undetected: it only keeps travel_limit from tripping), standby (vented) at 15.6 s, then the exciter's contactor welds at 21.14 s with the vehicle settling on its lower stop. Stop contacts while armed at 51.9, 27.8, 38.2, 27.4 mm/s (21.58-22.21 s), below 20 mm/s from 22.32 s. No output does better: forced from 21.14 s vent 51.4, land 50.1, hold 55.3, control with the damper 55.6 (later 91) mm/s. The valve only adds air and the nozzle (4.4 g/s) is the only outflow, so the loop's damping holds about 100-120 lbf at f_n on this weight (100 lbf inside 0.16 in for 18 s, 150 lbf reaches travel_limit after 16.7 s), and on the stop the preload that ends the bounces grows only at the nozzle's rate (about 0.9 psi/s, 500 lbf/s). Left to hardware: the E-stop chain removes the amplifier's power (exciter_feedback says so). Kept as a strict xfail (tests/test_random_safety.py XFAIL_REGRESSIONS)"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "123074.5144659211 N", start: at_height}
duration: "24 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0.627 s", do: arm}
  - {at: "4.716 s", do: exciter, force: "3431.81961174245 N", frequency: "1.792 Hz"}
  - {at: "6.739 s", do: fault, name: height_sensor_drift, value: "0.0003382799615991497 m/s"}
  - {at: "15.615 s", do: mode, value: standby}
  - {at: "21.140 s", do: fault, name: exciter_stuck_on}
expect: {trips_include: [exciter_window, exciter_feedback], final_state: armed}
