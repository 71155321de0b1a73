# A road that changes class: B, then D from 333 m, then B again from 750 m, at 60 km/h
# (the changes at 20 s and 45 s), for 65 s. The adaptive controller with the comfort
# preference harvests on B and drives the active law on D: regenerative -> active ->
# regenerative. Everything not set here is the nodes' own default.
#   simulate --params-file config/road_b_d_b.yaml
#   ros2 run road_profile_node road_profile_node --ros-args --params-file config/road_b_d_b.yaml
road_profile_node:
  ros__parameters:
    segment_starts: [0.0, 333.333, 750.0]   # m
    segment_classes: [B, D, B]
    duration: 65.0                          # s
harvest_controller:
  ros__parameters:
    preference: comfort
