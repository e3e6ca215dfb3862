description: "Drain 80,000 -> 20,000 lb at 670 lb/s, type 1 with the weight-rate feed-forward, nozzle sized for an adiabatic drain"
config: ../../config/sim.yaml
set:
  # (A1) at 20,000 lb is 2.14e-4 in^2/s for a spring at the configured temperature; eq. (4) is
  # adiabatic, and draining from 80,000 lb cools the remaining air to 0.72 T (isentropic), so
  # the nozzle must be 1/0.72 larger (2.97e-4): 3.2e-4 keeps the valve off its seat throughout.
  bleed.nozzle_coefficient: "3.2e-4 in^2/s"
  control.feedforward: true
io: direct
plant: {weight: "80000 lb", start: at_height}
duration: "110 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "20000 lb"}
