description: "Random-sequence finding (seed 23806, io direct, reduced to 4 actions): 12,338 lb armed, disarmed at 2.8 s (a controlled landing), the exciter's enable contactor welds at 4.2 s (exciter_stuck_on) and the exciter is set to 1,768 lbf at 8 Hz at 5.0 s. Far above f_n the vehicle shakes 0.56 mm at 28 mm/s velocity amplitude (F / (m w)) whatever the spring does, and the landing lowers it onto its stop: contacts at 30-64 mm/s. Expected to fail: the only output that keeps such a vehicle off its stops is holding it at height under control, which a disarmed stand does not do; exciter_feedback tells the operator to cut the amplifier's power (the E-stop chain does). A reaction that keeps or resumes control while an exciter that cannot be switched off shakes the vehicle is its own issue"
config: ../../../../config/sim.yaml
io: direct
plant: {weight: "12338 lb", start: at_height}
duration: "10.3 s"
timeline:
  - {at: "1.366 s", do: arm}
  - {at: "2.808 s", do: disarm}
  - {at: "4.240 s", do: fault, name: exciter_stuck_on}
  - {at: "4.999 s", do: exciter, force: "1768 lbf", frequency: "7.989 Hz"}
expect: {final_state: disarmed, trips_include: [exciter_feedback]}
