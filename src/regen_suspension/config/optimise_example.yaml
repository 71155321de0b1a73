# A design optimisation (study optimise, not a ROS params file): the machine, its coil,
# the damping it emulates, the mechanical damper and the battery voltage that maximise the
# net harvested power and minimise the W_k body acceleration and the tyre-load RMS over a
# mix of roads and speeds, with the peak suspension travel at most 80 mm. 64 trials of
# 3 runs of 60 s: 192 closed-loop runs, about 1-2 minutes on 2 cores. It writes the Pareto
# front and the chosen designs as params files:
#   study optimise --spec config/optimise_example.yaml --out results/optimise
#   simulate --params-file results/optimise/designs/balanced.yaml
duration_s: 60.0
settle_s: 2.0
seeds: {count: 1, base: 1}
mix:
  - {road_class: B, speed_kmh: 50, weight: 0.3}
  - {road_class: C, speed_kmh: 80, weight: 0.5}
  - {road_class: D, speed_kmh: 30, weight: 0.2}
controller: {strategy: regen, preference: comfort}
fixed:
  road_profile_node.d_omega: 0.004    # rad/m: a 60 s road at 80 km/h does not repeat
parameters:               # the search space: {low, high, scale}, or a list of choices
  boost_converter_node.machine_constant_n_per_a: {low: 10.0, high: 80.0}
  boost_converter_node.coil_resistance_ohm: {low: 0.2, high: 3.0, scale: log}
  harvest_controller.regen_damping: {low: 200.0, high: 3000.0}
  quarter_car_node.mechanical_damping: {low: 0.0, high: 1200.0}
  boost_converter_node.battery_open_circuit_voltage_v: [12.0, 48.0]
constraints:
  travel_peak_max_m: 0.08  # m: the largest peak suspension travel over the mix
trials: 64
batch: 16                 # trials evaluated at once (their cells in parallel)
sampler: {method: nsga2, seed: 1, population: 16}
