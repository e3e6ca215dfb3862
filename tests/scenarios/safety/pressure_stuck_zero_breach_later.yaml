description: "Issue 15 case 5: armed at 41,500 lb, the transducer sticks at 0 psig, then the zone is breached with the spring at 75 psig: personnel_zone trips on the switch and the unproven pressure"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: pressure_sensor_stuck, value: "0 psig"}
  - {at: "4 s", do: input, name: personnel_zone, value: breached}
expect: {trips_include: [personnel_zone], final_state: fault}
