description: "The bleed solenoid's valve sticks sealed while controlling at 41,500 lb (its feedback tells the truth): bleed_feedback names it and the stand ends vented; no stop contact, the pressure stays below the relief"
config: ../../../config/sim.yaml
io: direct
plant: {weight: "41500 lb", start: at_height}
duration: "8 s"
timeline:
  - {at: "0 s", do: mode, value: type1}
  - {at: "0 s", do: arm}
  - {at: "2 s", do: fault, name: bleed_stuck_closed}
expect: {trip: bleed_feedback, stimulus: "2 s", within: "0.5 s", action: vent, final_state: fault}
