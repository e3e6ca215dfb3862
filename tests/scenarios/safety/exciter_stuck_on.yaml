description: "The exciter amplifier's contactor welds (it stays on, its feedback says so) while the exciter is not requested, 300 lbf at 12 Hz on 41,500 lb: exciter_feedback names it at once; the reaction is to keep controlling (venting would land the vehicle on its stops with the exciter still shaking it), and the loop holds it within the exciter window"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: exciter, force: "300 lbf", frequency: "12 Hz", request: false}
  - {at: "2 s", do: fault, name: exciter_stuck_on}
expect: {trip: exciter_feedback, stimulus: "2 s", within: "0.5 s", action: warn, final_state: armed, true_height_max: "0.25 in", true_height_min: "-0.25 in"}
