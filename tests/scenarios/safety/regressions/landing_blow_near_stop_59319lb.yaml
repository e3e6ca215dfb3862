description: "Random-sequence finding (seed 24049, io can, reduced to 3 actions): 59,319 lb armed, disarmed at 19.0 s (a controlled landing), then at 26.3 s, as the vehicle sinks onto its lower stop on the bleed, a blow downward of 3,510 lbf for 31 ms (the generator's bound: a velocity change of 90 % of the 20 mm/s limit, 18 mm/s): it strikes the stop at 20.2 mm/s. The same class as landing_blow_near_stop_leak_55358lb and standby_blow_near_stop_40738lb: the contact is the blow's velocity change plus the landing's own motion, and nothing acts within the millimetres left. Expected to fail until the generator's blow bound knows how far the vehicle is from its stop"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "59319 lb", start: at_height}
duration: "27.7 s"
timeline:
  - {at: "0 s", do: arm}
  - {at: "18.978 s", do: disarm}
  - {at: "26.260 s", do: force_pulse, force: "-3510 lbf", duration: "0.031 s"}
expect: {final_state: disarmed}
