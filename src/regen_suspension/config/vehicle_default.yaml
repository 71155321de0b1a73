# The default vehicle (SPEC 2), for every node that models it: the wildcard section
# reaches all nodes, and each node reads only the parameters it declares.
# Use with any node: --ros-args --params-file config/vehicle_default.yaml
/**:
  ros__parameters:
    m1: 343.75          # sprung mass (kg)
    m2: 40.0            # unsprung mass (kg)
    k1: 20053.0         # suspension stiffness (N/m)
    k2: 182087.0        # tyre stiffness (N/m)
    c1: 1388.0          # design suspension damping, mechanical + electric (N·s/m)
    c2: 0.0             # tyre damping (N·s/m)
    mechanical_damping: 400.0  # mechanical damper in parallel with the machine (N·s/m);
                               # the machine emulates the rest of c1 in regenerative mode
