# A design sweep (study sweep, not a ROS params file): which machine constant, battery
# voltage and boost stage, with how much mechanical damping on how stiff a spring,
# harvest the most over a mix of roads and speeds, and what do comfort and road holding
# pay for it? 3 x 2 x 2 grid designs x 4 Sobol' points = 48 designs, each on 3 roads
# with 2 road realisations of 60 s: 288 closed-loop runs, about 1-2 minutes on 2 cores.
#   study sweep --spec config/sweep_example.yaml --out results/sweep
#   (ros2 run regen_suspension study sweep --spec $(ros2 pkg prefix regen_suspension)/share/regen_suspension/config/sweep_example.yaml --out results/sweep)
# Parameters are the nodes' (docs/parameters.md); each value is checked against the
# node's declared range before anything runs. Everything not named is the node's default.
duration_s: 60.0          # simulated time per run (s)
settle_s: 2.0             # start-up left out of the ride figures (s)
seeds: {count: 2, base: 1}   # realisations of each road; every design drives the same ones
mix:                      # shares of the driving time (normalised)
  - {road_class: B, speed_kmh: 50, weight: 0.3}
  - {road_class: C, speed_kmh: 80, weight: 0.5}
  - {road_class: D, speed_kmh: 30, weight: 0.2}
controller: {strategy: regen, preference: comfort}
fixed:
  road_profile_node.d_omega: 0.004    # rad/m: a 60 s road at 80 km/h does not repeat
parameters:               # grid axes, crossed: a list, or {low, high, num, scale}
  boost_converter_node.machine_constant_n_per_a: {low: 20.0, high: 60.0, num: 3}
  boost_converter_node.battery_open_circuit_voltage_v: [12.0, 48.0]
  boost_converter_node.converter_enabled: [true, false]
sample:                   # a joint Sobol' sample, crossed with the grid
  method: sobol           # sobol (n a power of 2), halton, lhs or random
  n: 4
  seed: 1
  parameters:
    quarter_car_node.mechanical_damping: {low: 0.0, high: 800.0}
    quarter_car_node.k1: {low: 15000.0, high: 30000.0}
