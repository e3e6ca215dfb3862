description: "The passing neighbour of exciter_stuck_on_resonant_standby_27668lb (seed 20899, reduced) with the exciter at 200 lbf instead of 772: 27,668 lb, 1.792 Hz (0.9 % above f_n), a slow height drift, standby (vented) at 15.6 s, the exciter's contactor welds at 21.14 s with the vehicle settling on its lower stop. exciter_window trips at once (the exciter is on outside the window), exciter_feedback warns at +0.2 s; the vent builds the preload (~0.9 psi/s) and the bounces on the stop stay at 14.2 mm/s at most (measured through both paths), below the 20 mm/s invariant: what a vent can hold"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "123074.5144659211 N", start: at_height}
duration: "24 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0.627 s", do: arm}
  - {at: "4.716 s", do: exciter, force: "200 lbf", frequency: "1.792 Hz"}
  - {at: "6.739 s", do: fault, name: height_sensor_drift, value: "0.0003382799615991497 m/s"}
  - {at: "15.615 s", do: mode, value: standby}
  - {at: "21.140 s", do: fault, name: exciter_stuck_on}
expect: {trips_include: [exciter_window, exciter_feedback], final_state: armed}
