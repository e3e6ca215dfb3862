description: "Random-sequence finding (seed 23748, io direct, reduced to 5 actions): 11,956 lb armed at height, disarmed at 3.35 s; the landing found the vehicle still 0.6 s later, 0.04 in below H, vented and was done. Two blows at 4.8 and 5.5 s (each a velocity change of 18 mm/s, the generator's bound) then set the vehicle bouncing 2 mm while it sank on the bleed, with no damper (the spring's own damping is 0.5 % of critical), and it struck the lower stop at 20.1 mm/s at 10.3 s, under a slow unannounced fill. A landing is now done only once the vehicle rests on its stop: until then a bounce that starts on the way down brings the damper back"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "11956 lb", start: at_height}
duration: "11.3 s"
timeline:
  - {at: "0 s", do: arm}
  - {at: "3.351 s", do: disarm}
  - {at: "4.831 s", do: force_pulse, force: "1821 lbf", duration: "0.0121 s"}
  - {at: "5.499 s", do: force_pulse, force: "-1535 lbf", duration: "0.0143 s"}
  - {at: "9.507 s", do: weight_ramp, rate: "52.16 lb/s", to: "26581 lb", inform: false}
expect: {final_state: disarmed}
