description: "Random-sequence finding (seed 30381, io can, found on 48d4c11 and on 83e7d24, reduced to 3 actions): 64,064 lb armed at height, disarmed 0.74 s later (the landing starts, the vehicle still), and 62 ms after the disarm the height reading jumps 0.39 in (height_sensor_jump). The jump started a bounce envelope at once and the landing's damper opened the supply isolation valve for 8 ms (invariant 7: isolation open in disarmed (land) while the vehicle does not truly move) until the jump check tripped height_sensor 10 ms after the jump (the CAN path's frame delay). Seed 25338's rule (a landing that went still brings its damper back only for a bounce seen for 40 ms, LAND_REENGAGE_NS) now holds for the whole landing: the damper engages only for a bounce seen for 40 ms (a disarm during a bounce: at once, it has been seen for longer)"
config: ../../../../config/sim.yaml
io: can
plant: {weight: "64064 lb", start: at_height}
duration: "1.808 s"
timeline:
  - {at: "0.000 s", do: arm}
  - {at: "0.743 s", do: disarm}
  - {at: "0.806 s", do: fault, name: height_sensor_jump, value: "-0.009948975336072996 m"}
expect: {trips_include: [height_sensor], final_state: fault}
