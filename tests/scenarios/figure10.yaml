description: "Figure 10: type 0 at one third of the rule's G_0, 0.1 in step, valve actuator with deadband and stem friction"
config: ../../config/sim.yaml
set:
  vehicle.reference_weight_fraction: 0.415
  control.gain_compensation: none
  control.g0_scale: 0.3333333
  supply.valve.deadband: 0.004        # positioner deadband, fraction of travel
  supply.valve.hysteresis: 0.004      # stem friction (backlash)
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type0}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: step, value: "0.1 in"}
