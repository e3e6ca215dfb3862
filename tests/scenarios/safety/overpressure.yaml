description: "Weight added (unannounced, 2,000 lb/s) beyond the heaviest vehicle at 100,000 lb: the spring approaches the relief set-point and vents"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "100000 lb", start: at_height}
duration: "16 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "2000 lb/s", to: "112000 lb", inform: false}
  - {at: "14 s", do: reset}     # accepted: the vented spring is back below the threshold
expect: {trip: overpressure, action: vent, latched_until: "14 s", final_state: disarmed, pressure_max: "215 psig"}
