# Every parameter of the system with its default, in ROS 2 params-file form.
#
#   ros2 run dc_servo_friction drive --ros-args --params-file config/dc_servo.yaml
#   dc-servo simulate --config config/dc_servo.yaml     (dc-servo run --config ... as well)
#
# "/**" holds every key of the one schema (dc_servo_friction/core/schema/; `dc-servo params`
# lists units, ranges and descriptions); each node declares only the keys it uses (NODE_KEYS there)
# and ignores the others. There are no per-node sections on purpose: ROS lets a node's own section
# beat a command-line `-p key:=value`, so with this layout every `-p` wins over this file.
# Regenerate: python -c "from dc_servo_friction.system.plan import write_default_config as w; w()"
# test/nodes/test_nodes_config.py checks that this file equals the schema's defaults.
/**:
  ros__parameters:
    drive:
      R_A: 2.0
      L_A: 0.004
      K_phi: 0.1
      J: 0.0002
      voltage_limit: 24.0
      current_limit: 5.0
      external_torque: 0.0
      substeps: 10
    friction:
      enabled: true
      sigma0: 1000.0
      sigma1: 0.4472135954999579
      alpha2: 0.0005
      Fc: 0.02
      Fs: 0.03
      vs: 0.1
    nominal:
      R_A_factor: 1.0
      L_A_factor: 1.0
      K_phi_factor: 1.0
      J_factor: 1.0
    control:
      rate_hz: 1000.0
      T_F: 0.001
      wc_ratio: 12.0
      Kp_schedule: paper
      Kp: 10.0
      Kp_xd: 1.0
      Kp_table_xd:
      - 0.0001
      - 1.0
      Kp_table_gain:
      - 16.0
      - 1.0
      stability_policy: clamp
      min_gain_margin_db: 6.0
      min_phase_margin_deg: 30.0
      plant_error: 0.2
      family_min_gain_margin_db: 1.0
      integral_wi: 10.0
    compensation:
      mode: inverse_model
      tau_q: 0.0022
      lead_factor: 1.0
      tau_q_model_following: 0.05
      u_hat_source: command
      gain: 1.0
      lugre_factor: 1.0
    reference:
      name: paper
      amplitude: 0.01
      frequency: 0.15915494309189535  # 1 / (2 pi) Hz, the paper's (0: derive from friction.vs)
      periods: 2.0
      duration: 0.0
    analysis:
      stuck_velocity: 0.0001
    timing:
      mode: realtime
      min_in_time: 0.5
      command_timeout: 0.05
      drive_state_subscribers: 1
      wait_subscribers: 0
      model_lead: 2
      follower_max_lag: 100
      rt_priority: 0
      phase: 0.5
      model_timeout: 1.0
      busy_wait: 5.0e-05
      stamp_tolerance: 1.0
      clock_divider: 10
      multiple_publishers: safe_state
      peer_log_period: 2.0
      diagnostics_period: 1.0
      stop_timeout: 4.0
      lockstep_peers: controller model reference recorder
      start_timeout: 120.0
      settle: 0.2
      exit_when_done: true
    recorder:
      output: ''
      storage: mcap
      flush_period: 0.1
      queue_size: 200000
      discovery_period: 1.0
