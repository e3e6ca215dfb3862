description: "Issue 15 case 6: 7,000 lbf at 1.66 Hz (near f_n) on 100,000 lb: the bounce envelope grows 2 in/s; the exciter is withdrawn from the envelope's growth before ±0.25 in, the damper takes the bounce down, nothing vents"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "100000 lb", start: at_height}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: exciter, force: "7000 lbf", frequency: "1.66 Hz"}
expect: {trip: exciter_window, action: damp, final_state: armed, true_height_max: "0.25 in", true_height_min: "-0.25 in", trips_only: [exciter_window]}
