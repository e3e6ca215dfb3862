description: "Random-sequence finding (seed 25338, io direct, reduced to 7 actions), found on a change of this very stop: a landing is done only once the vehicle rests on its stop, and a bounce on the way down brings the damper back. Here a disarmed 25,566 lb vehicle whose landing had gone still while airborne had its height reading jump when a height_sensor_drift fault (0.023 in/s for 11 s, about 0.25 in) was cleared; the jump started a bounce envelope at once, and the damper opened the supply isolation valve (invariant 7, isolation open in disarmed (land)) until the jump check tripped. A landing that went still brings its damper back only for a bounce seen for 40 ms (LAND_REENGAGE_NS); the height check trips on a jump within 8 ms first"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "25566 lb", start: at_height}
duration: "25 s"
timeline:
  - {at: "6.785 s", do: fault, name: isolation_stuck_open}
  - {at: "9.589 s", do: clear_fault, name: isolation_stuck_open}
  - {at: "10.924 s", do: mode, value: standby}
  - {at: "12.734 s", do: fault, name: height_sensor_drift, value: "0.0005829 m/s"}
  - {at: "13.945 s", do: reset}
  - {at: "14.669 s", do: arm}
  - {at: "21.273 s", do: disarm}
  - {at: "23.966 s", do: clear_fault, name: height_sensor_drift}
expect: {trips_include: [height_sensor]}
