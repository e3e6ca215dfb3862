description: "Issue 15 case 5: the spring transducer reads 0 psig (its isolation valve left shut) while the vehicle floats at 75 psig; the zone is breached: arming is refused whatever the pressure reads, and the 20 psig switch and the force balance say the spring is above it"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "6 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0.2 s", do: fault, name: pressure_sensor_stuck, value: "0 psig"}
  - {at: "1 s", do: input, name: personnel_zone, value: breached}
  - {at: "1.5 s", do: arm}
expect: {trip: personnel_zone, stimulus: "1 s", within: "0.02 s", action: vent, final_state: fault, refused: [arm]}
