description: "The spring ends up carrying 20,000 lb less than the weight latched at arm and the programme never said so: implausible pressure, vent"
config: ../../../config/sim.yaml
set: {bleed.nozzle_coefficient: "3.2e-4 in^2/s"}   # a nozzle that follows: control holds height
io: direct
plant: {weight: "60000 lb", start: at_height}
duration: "40 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: weight_ramp, rate: "800 lb/s", to: "30000 lb", inform: false}
expect: {trip: pressure_sensor, action: vent, final_state: fault}
