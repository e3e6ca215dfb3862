description: "Random-sequence finding (seed 22172, io direct, reduced to 4 actions): 55,358 lb armed at height, disarmed at 3.2 s (a controlled landing: still, then vented), a 1.3 K_N leak from 5.7 s (the spring sinks on nozzle and leak, about twice as fast), then while the vehicle hovers 3 mm above its lower stop a blow of 4,267 lbf for 23.8 ms (the generator's bound: a velocity change of 90 % of the 20 mm/s contact limit, 18 mm/s). The vehicle bounces on the stop at 14, then 24.1 mm/s (the spring below float pressure accelerates each downswing); with the landing's damper brought back for a bounce that starts before the vehicle rests (seed 23748's fix) 21.9 then 22.6 mm/s. Without the leak the same blow gives 19.0 mm/s; with the blow cut to 75 % of the limit, 20.5 mm/s. No output adds force within 3 mm: admitting air during a landing raised such contacts (20.3 to 33.6 mm/s, tried on seed 21263). Expected to fail: a blow bound that knows how far the vehicle is from its stop would be the fair demand"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "55358 lb", start: at_height}
duration: "12 s"
timeline:
  - {at: "0.436 s", do: arm}
  - {at: "3.246 s", do: disarm}
  - {at: "5.676 s", do: fault, name: leak, value: "1.278e-07 m^2/s"}
  - {at: "7.184 s", do: force_pulse, force: "4267 lbf", duration: "0.0238 s"}
expect: {final_state: disarmed}
