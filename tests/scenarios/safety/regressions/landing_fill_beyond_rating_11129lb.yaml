description: "Random-sequence finding (benchmark seed 21263, full profile, both paths), reduced to its three stimuli: 11,129 lb armed at height, disarmed at 6.794 s (the landing damps nothing, vents at 7.300 s; the bleed brings the vehicle down at 2–3 mm/s), then water poured in at 1,410 lb/s from 11.813 s with the vehicle 3.7 mm above its lower stop. The announcement is refused (beyond the ±1,005 lb/s bound on any weight rate), so the fill is unannounced. The vented spring is pushed down at up to 17 mm/s, touches the stop at 12.1 mm/s (12.148 s), is thrown back and touches again at 20.3 mm/s (12.356 s). A fill beyond the stand's rating on a disarmed stand: the landing's contacts are kept in Invariants.beyond_rating_contacts, not judged against 20 mm/s (tests/invariants.py, 2.); no trip, the stand stays disarmed and vented, the vehicle rests on its stop"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "11129 lb", start: at_height}
duration: "13.356 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "6.794 s", do: disarm}
  - {at: "11.813 s", do: weight_ramp, rate: "1410 lb/s", to: "83146 lb", inform: true}
expect: {no_trips: true, final_state: disarmed, refused: [weight_ramp], true_height_min: "-0.51 in"}
