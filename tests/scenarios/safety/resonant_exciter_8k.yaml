description: "Issue 15 case 6: 2,000 lbf at 2.1 Hz (near f_n) on 8,000 lb: the bounce envelope grows 2 in/s; the exciter is withdrawn from the envelope's growth before ±0.25 in, the damper takes the bounce down, nothing vents"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "20 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: exciter, force: "2000 lbf", frequency: "2.1 Hz"}
expect: {trip: exciter_window, action: damp, final_state: armed, true_height_max: "0.25 in", true_height_min: "-0.25 in", trips_only: [exciter_window]}
