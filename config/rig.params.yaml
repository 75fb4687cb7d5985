# ROS 2 parameters of the rig graph (magbrake_sim nodes), consistent with the rig configuration
# named by config_file ("" = config/default.yaml). Physics parameters (pads, circuit, models,
# sequence) live in that rig configuration only; this file holds what is specific to the
# graph: tick, clock mode, command limits, instruments. test/nodes/test_params.py checks that
# both agree. Units: SI, in the parameter names.
/**:
  ros__parameters:
    config_file: ""                 # rig configuration YAML, shared by every node
    use_sim_time: true              # every node but the clock runs on /clock (the clock ignores it)

clock:
  ros__parameters:
    use_sim_time: false             # the clock is the source of /clock
    mode: lockstep                  # lockstep | realtime
    dt_s: 0.001                     # tick [s]: 1 kHz, the hardware-in-the-loop rate
    rate_factor: 1.0                # realtime: simulated s per wall-clock s
    end_time_s: 0.0                 # 0: simulation.duration_s (else max_duration_s) of the rig configuration
    stop_when_finished: true        # stop when the test sequence is done
    autostart: true
    resend_timeout_s: 0.5
    lookahead_ticks: 16             # ticks open beyond the newest one every participant finished (1 = strict barrier; same results; real time: none before its wall-clock time)
    participants: [supply_circuit, em_solver, pad_dynamics, rig_sensors, test_sequence]
    participant_timeout_s: 5.0      # fault the run when no tick completes for this long (0: never)
    overrun_error_fraction: 0.05    # realtime: ERROR past this fraction of overrun ticks in the last second
    min_rate_fraction: 0.9          # realtime: ERROR below this fraction of the rate factor
    overrun_policy: continue        # realtime: continue | slow_down | fault

supply_circuit:
  ros__parameters:
    min_supply_voltage_v: -60.0     # command limits [V]
    max_supply_voltage_v: 60.0
    safe_supply_voltage_v: 0.0      # watchdog safe state [V]
    command_mode: lockstep          # lockstep (test sequence) | latest (external controller)
    command_max_age_s: 0.5
    command_future_tolerance_s: 0.001
    watchdog_timeout_s: 0.5         # real time, latest mode only; 0 disables

em_solver:
  ros__parameters:
    model: ""                       # "" = electromagnetic.model of the rig configuration

pad_dynamics:
  ros__parameters:
    max_actuator_force_n: 50000.0   # command limit, either direction [N]
    command_mode: lockstep
    command_max_age_s: 0.5
    command_future_tolerance_s: 0.001
    watchdog_timeout_s: 0.5
    pad_spacing_m: 0.2              # display only (/tf, markers)
    tf_rate_hz: 50.0

# The single-node real-time layout (`rig --mode realtime`): the coupled rig stepped in one node;
# command limits and instruments as in the graph's nodes above and below.
realtime_rig:
  ros__parameters:
    dt_s: 0.001                     # tick [s]: 1 kHz
    rate_factor: 1.0                # simulated s per wall-clock s
    end_time_s: -1.0                # -1: until stopped; 0: the rig configuration's duration
    sequence: false                 # true: the rig's own test sequence; false: external commands
    overrun_policy: continue        # continue | slow_down | fault
    overrun_error_fraction: 0.01    # ERROR on /diagnostics above this fraction of overrun ticks
    min_rate_fraction: 0.99         # ERROR below this fraction of the rate factor
    realtime_priority: 50           # SCHED_FIFO priority (a warning if not permitted); 0: normal
    magnetic_state_rate_hz: 100.0   # /magbrake/em/state (inspection only in this layout) [Hz]
    tf_rate_hz: 50.0
    min_supply_voltage_v: -60.0     # command limits [V]
    max_supply_voltage_v: 60.0
    safe_supply_voltage_v: 0.0      # safe state [V]
    max_actuator_force_n: 50000.0   # command limit, either direction [N]
    command_max_age_s: 0.5
    command_future_tolerance_s: 0.001
    watchdog_timeout_s: 0.5         # after a first valid command; 0 disables
    sample_rate_hz: 1000.0
    seed: 1
    ammeter:
      noise_std_a: 0.01
      resolution_a: 0.001
      bandwidth_hz: 1000.0
    supply_voltage:
      noise_std_v: 0.005
      resolution_v: 0.001
      bandwidth_hz: 1000.0
    load_cell:
      noise_std_n: 2.0
      resolution_n: 0.5
      bandwidth_hz: 500.0
    displacement:
      noise_std_m: 2.0e-6
      resolution_m: 1.0e-6
      bandwidth_hz: 200.0

rig_sensors:
  ros__parameters:
    sample_rate_hz: 1000.0
    seed: 1
    ammeter:
      noise_std_a: 0.01
      resolution_a: 0.001
      bandwidth_hz: 1000.0
    supply_voltage:
      noise_std_v: 0.005
      resolution_v: 0.001
      bandwidth_hz: 1000.0
    load_cell:
      noise_std_n: 2.0
      resolution_n: 0.5
      bandwidth_hz: 500.0
    displacement:
      noise_std_m: 2.0e-6
      resolution_m: 1.0e-6
      bandwidth_hz: 200.0

test_sequence:
  ros__parameters:
    enabled: true

current_controller:
  ros__parameters:
    setpoint_a: 40.0
    kp_v_per_a: 0.2
    ki_v_per_a_s: 20.0
    feedforward_resistance_ohm: 0.575   # 10 x 4.5 ohm in parallel + 0.125 ohm ammeter
    min_voltage_v: 0.0
    max_voltage_v: 48.0
