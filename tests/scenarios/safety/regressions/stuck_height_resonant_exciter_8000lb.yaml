description: "Random-sequence finding (the lost session's seed 4857, re-derived on today's main): 8,000 lb armed in type 1, the height reading stuck but noisy (undetectable at rest), then a 3,000 lbf exciter at 2.1 Hz, this weight's natural frequency. The stuck reading blinded exciter_window and the vehicle struck the upper stop at 229 mm/s 92 ms after the exciter started; gas_balance named the sensor 48 ms after the contact (at 11,840 lb and 2.05 Hz: 187 mm/s). exciter_window now also watches the motion the spring pressure sees (sealed adiabatic gas about the slow centre, in quadrature, with the growth term): the exciter is withdrawn 24 ms after it starts, peak 0.25 in, no contact, and gas_balance vents"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "8000 lb", start: at_height}
duration: "4 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: fault, name: height_sensor_stuck}
  - {at: "2 s", do: exciter, force: "3000 lbf", frequency: "2.1 Hz"}
expect: {trip: exciter_window, stimulus: "2 s", within: "0.06 s", action: damp, trips_include: [gas_balance], final_state: fault, true_height_max: "0.35 in"}
