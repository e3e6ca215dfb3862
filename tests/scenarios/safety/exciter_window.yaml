description: "Exciter running, the height is commanded outside the exciter window: permission withdrawn; back inside it stays off until asked again"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "16 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "1 s", do: exciter, force: "200 lbf", frequency: "12 Hz"}
  - {at: "3 s", do: set_height, value: "0.3 in"}
  - {at: "8 s", do: exciter_request}          # refused: outside the window
  - {at: "9 s", do: set_height, value: "0 in"}
  - {at: "14 s", do: exciter_request}         # granted again
expect: {trip: exciter_window, action: damp, final_state: armed}
