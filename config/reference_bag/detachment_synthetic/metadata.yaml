rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    command: magbrake bag synth --out config/reference_bag/detachment_synthetic 
      --model magnetic_circuit --rate 1000 --seed 1
    generator: rig_bridge.synth
    instruments: '{"ammeter": {"bandwidth_hz": 1000.0, "noise_std_a": 0.01, "resolution_a":
      0.001}, "displacement": {"bandwidth_hz": 200.0, "noise_std_m": 2e-06, "resolution_m":
      1e-06}, "load_cell": {"bandwidth_hz": 500.0, "noise_std_n": 2.0, "resolution_n":
      0.5}, "sample_rate_hz": 1000.0, "supply_voltage": {"bandwidth_hz": 1000.0, "noise_std_v":
      0.005, "resolution_v": 0.001}}'
    model: magnetic_circuit
    rate_hz: '1000'
    seed: '1'
    synthetic: 'true'
    time_base: sim_time
    winding_temperature_rise_K: '0.06765'
  duration:
    nanoseconds: 1700468084
  files:
  - duration:
      nanoseconds: 1700468084
    message_count: 3583
    path: detachment_synthetic.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 3583
  relative_file_paths:
  - detachment_synthetic.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 1701
    topic_metadata:
      name: /magbrake/instruments/readings
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 100
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: magbrake_msgs/msg/InstrumentReadings
      type_description_hash: 
        RIHS01_cc5a68a582d19f9b3551635e64191ae90756cae65b4da514ed961c7bb2f7d7ff
  - message_count: 171
    topic_metadata:
      name: /magbrake/command/supply_voltage
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: magbrake_msgs/msg/SupplyCommand
      type_description_hash: 
        RIHS01_6a510203dbc0abcc223c66dd89d3c3b07b4ff9e031e63ffd4426e422fc21f006
  - message_count: 1701
    topic_metadata:
      name: /magbrake/command/actuator_force
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 10
        durability: volatile
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: magbrake_msgs/msg/ActuatorCommand
      type_description_hash: 
        RIHS01_2ddfffb0993b01f65c4c901c3ff90b01cbc15507e09162af0a0d73eab3906dd9
  - message_count: 10
    topic_metadata:
      name: /magbrake/sequence/status
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 4294967295
          sec: 2147483647
        depth: 1
        durability: transient_local
        history: keep_last
        lifespan:
          nsec: 4294967295
          sec: 2147483647
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 4294967295
          sec: 2147483647
        reliability: reliable
      serialization_format: cdr
      type: magbrake_msgs/msg/SequenceStatus
      type_description_hash: 
        RIHS01_4cba0d12563f909dcbe267ccfd71024dbe1e9a04036b8b0f18a7157a54bc7585
  version: 9
