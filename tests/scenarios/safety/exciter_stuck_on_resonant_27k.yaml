description: "The exciter amplifier's contactor welds while the exciter is not requested, 100 lbf at 1.792 Hz on 27,668 lb: 0.9 % above this weight's f_n (1.776 Hz), the resonant case of exciter_stuck_on.yaml. exciter_feedback names it at +0.2 s; the loop keeps controlling, exciter_window engages the damper once the growing bounce's envelope reaches the window (at 5.0 s), and the damper holds it inside ±0.16 in for 18 s (measured ±0.145 in direct, ±0.158 in through CAN). This is about the most the air can damp at f_n on this weight (the valve only adds air, the nozzle is the only outflow): 120 lbf stays inside ±0.24 in, 150 lbf reaches travel_limit after 16.7 s, and 772 lbf (regressions/exciter_stuck_on_resonant_standby_27668lb.yaml) is beyond any output"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "27668 lb", start: at_height}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: exciter, force: "100 lbf", frequency: "1.792 Hz", request: false}
  - {at: "2 s", do: fault, name: exciter_stuck_on}
expect: {trip: exciter_feedback, stimulus: "2 s", within: "0.21 s", action: warn, trips_include: [exciter_window], final_state: armed, true_height_max: "0.2 in", true_height_min: "-0.2 in"}
