# The Langley air-spring stand of Dixon & Pearson (1966), as the paper describes it.
# Every quantity carries its unit; the loader converts to SI once (pint) and checks ranges.
# Values marked "(assumed)" are not in the paper; they are engineering choices of ours and
# each says why. See ../shared/PAPER_NOTES.md for how the paper's garbled passages read.
stand_id: langley-1966
display_units: us            # us: lb, in, psig, Hz | si: N, m, Pa, Hz

spring:                      # DESCRIPTION, eq. (2), TESTS
  bellows_count: 2
  effective_area: "552 in^2"        # A_H of both bellows at h = H (fig. 7, TESTS)
  area_slope: "40.3 in"             # l, A = A_H - l*dh (fig. 8, at 40,750 lb)
  design_height: "7.25 in"          # H, unstressed height
  volume_per_bellows: "2175 in^3"   # water volume at H; V_H = 2 x 2175 in^3, A_W = V_H/H = 600 in^2
  sidewall_damping: "7 lbf*s/in"    # lambda_W from bounce tests (includes the lateral cables)
  gamma: 1.4                        # adiabatic compression of air

air:
  temperature: "539.67 degR"        # 80 degF: gives tau_N = 60 s with K_N below (paper notes 2)
  gas_constant: "287.05 J/(kg*K)"   # dry air
  atmospheric_pressure: "14.7 psia"
  gravity: "386 in/s^2"             # the paper's g (m = W/g)

bleed:
  nozzle_coefficient: "15e-5 in^2/s"  # K_N as tested; weight flow w_N = K_N*p (p absolute, psi)

vehicle:
  weight_min: "8000 lb"
  weight_max: "100000 lb"
  reference_weight_fraction: 0.5    # tuning rules evaluated at 50 % of maximum weight (appendix C)
  max_drain_rate: "670 lb/s"        # 1 % of maximum weight per second (SUMMARY, appendix C)
  drain_weight_min_fraction: 0.2    # drains run between 20 % ...
  drain_weight_max_fraction: 0.8    # ... and 80 % of maximum weight (appendix C)

limits:
  stop_travel: "0.5 in"             # mechanical stops on the jig and inside the bellows, +/- about H
  exciter_travel: "0.25 in"         # smallest exciter's displacement limit, +/-
  personnel_pressure: "20 psig"     # nobody inside the enclosure above this
  # Bellows rating (assumed): each bellows carries ~50,000 lb at H (DESCRIPTION), i.e. ~181 psig;
  # we take a 250 psig rating, and the relief valves crack at 205 psig: above the 188 psig that
  # 100,000 lb needs on the upper stop (A = A_H - l*0.5 in), below the rating.
  pressure_rating: "250 psig"
  pressure_margin_fraction: 0.05    # design check: max operating pressure 5 % below relief
  # (assumed) steel stop on a rubber pad, 100x the sealed spring's ~2e4 lbf/in: 100,000 lb sinks
  # 0.05 in into it. Contact mode 50 Hz at 8,000 lb (the plant sub-steps resolve it).
  stop_stiffness: "2e6 lbf/in"
  stop_damping: "4000 lbf*s/in"     # (assumed) zeta 0.09 at 100,000 lb, 0.31 at 8,000 lb on the pad
  relief:
    setpoint: "205 psig"
    full_open_overpressure: "10 psi"
    capacity: "2 lb/s"              # (assumed) far above the supply valve's capacity

requirements:                       # DESCRIPTION, requirement (2)
  natural_frequency_max_at_min_weight: "4.5 Hz"
  natural_frequency_max_at_max_weight: "1.8 Hz"
  tau_ratio_min: 100                # tau_N/tau_n >= 100: validity of the linear analysis (B8)

supply:
  # (assumed) a 300 psig receiver: enough to fill 100,000 lb (181 psig) subsonically.
  pressure: "300 psig"
  pressure_low: "220 psig"          # below this the supply cannot hold the heaviest vehicle with margin
  valve:                            # single-seated globe valve, electropneumatic positioner
    characteristic: linear          # linear | equal_percentage (appendix C gain compensation)
    rangeability: 50                # equal-percentage valves only
    flow_capacity: "0.25 lb/s"      # (assumed) choked flow full open at rated supply; bleed needs <= 0.03
    critical_pressure_ratio: 0.528  # air
    # (assumed) positioner lag. The paper's linear model has none; each 10 ms here costs the type 0
    # step about 0.03 of damping (50 ms: 0.59, outside the paper's 0.6-0.8 band; 20 ms: 0.67).
    actuator_time_constant: "20 ms"
    actuator_rate_limit: "10 1/s"   # (assumed) full stroke in 0.1 s (fraction of travel per second)
    deadband: 0.0                   # ideal positioner; the figure-10 scenario sets a deadband
    hysteresis: 0.0
    stiction: 0.0                   # stick band S (stick-slip), fraction of travel; figure 10 sets it
    slip_jump: 0.0                  # slip jump J <= S

sensors:
  potentiometer:                    # rectilinear film potentiometer on a stabilised 100 V supply
    supply: "100 V"
    gain: "10 V/in"                 # G_f: 10 in electrical stroke over 100 V (assumed)
    voltage_at_design_height: "50 V"  # E_0 at h = H: mid-stroke
    adc_bits: 16                    # 1.5 mV per count = 0.00015 in
    adc_full_scale: "100 V"
    noise_rms: "2 mV"
  spring_pressure:
    range: "300 psig"
    adc_bits: 16
    noise_rms: "0.02 psi"
  supply_pressure:
    range: "500 psig"
    adc_bits: 12
    noise_rms: "0.2 psi"

control:
  # 250 Hz: the suspension mode is near 2 Hz and the tuned loop's poles sit below 1.5 Hz, so
  # 4 ms is more than 100 samples per spring period (PAPER_NOTES 16: 5 ms already reproduces the
  # continuous step response within 1 %). The exciter shakes the vehicle at 5-200 Hz: the ADC node
  # averages over each 4 ms report (boxcar, first null at 250 Hz) and the two filter lags
  # (tau_a ~ 0.13 s) attenuate what still aliases (200 Hz folds to 50 Hz: -65 dB through the lags).
  loop_rate: "250 Hz"
  gains: auto                       # auto: paper's rules at 50 % of max weight | explicit
  g0_scale: 1.0                     # figure 10 used one third of the rule's G_0
  # explicit_gains: {G_0: 413, tau_a: "132 ms", tau_b: "132 ms", G_i: 0.0709, tau_i: "93.3 ms"}
  gain_compensation: pressure       # none | valve (appendix C's equal-percentage valve) | pressure (C1)
  compensation_filter: "2 s"        # the schedule follows weight, not the 2 Hz bounce
  setpoint_slew: "0 in/s"           # 0: operator steps are steps (the paper's step tests)
  start_slew: "0.1 in/s"            # after arming, the set-point ramps from where the vehicle is
  feedforward: true                 # drain rate fed forward into the supply flow (beyond the paper)
  integrator_limit: "100 V"         # type 1 E_0 command stays inside the potentiometer's range

# safety: interlock thresholds. Langley uses every default, so the section is absent; a stand
# commissioned differently writes only what it changes, with units. Keys, defaults and ranges:
# docs/SAFETY.md, "Timing thresholds in the stand config" (generated from airspring_rt/config.py).
# For example:
# safety:
#   weight_change_time: "2 s"        # weight_change names a rate off the announced one this long
#   force_balance_time: "0.3 s"      # force_balance: force out of range this long
#   feedforward_margin: "0.05 in"    # a false announcement is dropped this far off height ...
#   feedforward_lead: "0.2 s"        # ... judged this far ahead at the height rate
#   damper_settle: "2 s"             # the damper waits for the set-point to stand this long
#   land_still_rate: "5 mm/s"        # a landing vents once slower than this for a bounce period
#   interlocks:                      # any row by name: debounce (all), clear (rows that clear)
#     leak: {debounce: "2 s", clear: "5 s"}
#     supply_pressure_low: {debounce: "200 ms"}

daemon:
  mavlink:
    address: "127.0.0.1:14560"      # loopback only; reach it from elsewhere through ssh -L
    system_id: 1
    component_id: 1
    signing_key: /etc/airspring-rt/mavlink.key   # 32 bytes, mode 0600; every state change must be signed
    telemetry_rate: "10 Hz"
  record:
    directory: /var/lib/airspring-rt/runs   # AIRSPRING_RECORD_DIR or --record-dir override it
    rotate_size: "512 MiB"
    rotate_interval: "1 hour"
    flush_interval: "0.25 s"              # a crash loses at most this + one write (< 0.5 s)
  realtime:
    priority: 70                    # SCHED_FIFO
    cpus: "1"                       # keep the loop off CPU 0 (interrupts)
    lock_memory: true
    require: "gc_frozen,sched_fifo,mlockall"   # the stand refuses to arm without them
  log_level: info

can:                                # the real stand
  interface: socketcan
  channel: can0
  bitrate: 500000
