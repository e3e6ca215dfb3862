description: "Issue 15 case 3: the supply falls to 200 psig mid-drain (670 lb/s, announced): a sealed spring would rise onto the upper stop as the weight drains, so the hold keeps controlling (exciter off) until the weight stops falling, then seals"
config: ../../../config/sim.yaml
set: {bleed.nozzle_coefficient: "3.2e-4 in^2/s"}
io: direct
plant: {weight: "80000 lb", start: at_height}
duration: "60 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "5 s", do: weight_ramp, rate: "670 lb/s", to: "60000 lb"}
  - {at: "15 s", do: supply, pressure: "200 psig"}
expect: {trip: supply_pressure_low, action: hold, final_state: fault, true_height_max: "0.1 in", true_height_min: "-0.1 in"}
