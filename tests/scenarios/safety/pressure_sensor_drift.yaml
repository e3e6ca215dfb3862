description: "The spring transducer drifts +1 psi/s at height (no flag): the gas law sees a pressure change no flow explains while the force balance moves with it; gas_balance vents within its bound after the drift has grown past the tolerance (measured 0.88 s)"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "6 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: pressure_sensor_drift, value: "1 psi/s"}
expect: {trip: [gas_balance, force_balance, pressure_sensor], stimulus: "2 s", within: "1.2 s", action: vent, final_state: fault, pressure_max: "80 psig"}
