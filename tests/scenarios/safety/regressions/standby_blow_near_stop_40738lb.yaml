description: "Random-sequence finding (seed 23303, io can, reduced to 4 actions): 40,738 lb at height, mode standby (the spring vents: the vehicle sinks onto its lower stop on the nozzle at 2-6 mm/s, riding a small bounce), armed in standby, a small blow, then 3.2 s later, 0.2 mm above the stop, a blow downward of 3,939 lbf for 19 ms (the generator's bound: a velocity change of 90 % of the 20 mm/s limit, 18 mm/s). The vehicle meets the stop at 15 mm/s while the blow still pushes, rebounds at 18.5 mm/s and falls back onto it at 20.3 then 21.4 mm/s while armed (in standby). With the blow cut to 75 % of the limit still 20.3 mm/s. Nothing can act within 0.2 mm, and standby's outputs are the vent's. Expected to fail: a blow bound that knows how far the vehicle is from its stop would be the fair demand (as landing_blow_near_stop_leak_55358lb)"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "40738 lb", start: at_height}
duration: "8.5 s"
timeline:
  - {at: "3.382 s", do: mode, value: standby}
  - {at: "4.112 s", do: arm}
  - {at: "4.275 s", do: force_pulse, force: "781 lbf", duration: "0.0353 s"}
  - {at: "7.417 s", do: force_pulse, force: "-3939 lbf", duration: "0.019 s"}
expect: {final_state: armed}
