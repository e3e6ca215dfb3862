description: "The exciter at 5, 10, 20 and 30 Hz (500 lbf) on 41,500 lb under type 1: the vibration test the stand exists for; no trip, no warning"
config: ../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "24 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: exciter, force: "500 lbf", frequency: "5 Hz"}
  - {at: "7 s", do: exciter, force: "500 lbf", frequency: "10 Hz", request: false}
  - {at: "12 s", do: exciter, force: "500 lbf", frequency: "20 Hz", request: false}
  - {at: "17 s", do: exciter, force: "500 lbf", frequency: "30 Hz", request: false}
  - {at: "22 s", do: exciter, force: "0 lbf", frequency: "30 Hz"}
