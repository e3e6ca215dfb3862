description: "Two faults, then people: armed at 41,500 lb, the 20 psig switch sticks 'below' (1 s), then the transducer sticks at 0 psig (2 s): the readings agree, the model does not, and the stand vents; the vehicle lands with the spring still far above 20 psig. The zone breached at 12 s must trip personnel_zone although both pressure channels read low: the pressure stays unproven, bounded from the relief set-point down by the nozzle law, until that bound is below 20 psig"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "16 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: fault, name: pressure_switch_stuck_low}
  - {at: "2 s", do: fault, name: pressure_sensor_stuck, value: "0 psig"}
  - {at: "12 s", do: input, name: personnel_zone, value: breached}
expect: {trip: personnel_zone, stimulus: "12 s", within: "0.02 s", action: vent, final_state: fault}
