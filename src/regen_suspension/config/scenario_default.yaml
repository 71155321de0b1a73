# The default scenario: ISO 8608 class C at 60 km/h for 120 s, physics at 1 kHz,
# 20 blocks of 50 samples per simulated second, lockstep, the adaptive controller.
# Use with any node, the launch file or simulate: --params-file config/scenario_default.yaml
road_profile_node:
  ros__parameters:
    road_class: C
    phi0: 0.0                 # > 0 overrides road_class (m³/rad)
    seed: 1
    speed_kmh: 60.0
    duration: 120.0           # s
    physics_rate_hz: 1000.0
    exchange_rate_hz: 20.0    # blocks per simulated second (50 samples each)
    lookahead_blocks: 2
    clock_rate_hz: 20.0
    time_mode: lockstep       # or paced
    rate_factor: 1.0
quarter_car_node:
  ros__parameters:
    use_sim_time: true
    state_decimation: 1       # every physics sample on /suspension/state (1 kHz)
harvest_controller:
  ros__parameters:
    use_sim_time: true
boost_converter_node:
  ros__parameters:
    use_sim_time: true
