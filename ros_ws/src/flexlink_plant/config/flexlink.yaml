# flexlink parameters: the paper's values. Use with
#   plant_node --ros-args --params-file config/flexlink.yaml
# The /** section is read by every node: the plant simulates this beam and the controller
# builds its design model from the same numbers; both nodes need the plant's modes and step and
# the control period (the plant holds the command between control instants).
# The node sections are keyed /**/<node> so that they apply in any namespace
# (-r __ns:=/arm1, launch's namespace:=arm1) as in the root one; a plain <node> key would
# match /<node> only.
/**:
  ros__parameters:
    plant:
      modes: 4
      step: 0.001              # [s]
    control:
      period: 0.001            # T_c [s], a whole multiple of plant.step
    beam:
      length: 0.9              # l [m]
      youngs_modulus: 2.06e+11 # E [Pa]
      area_moment: 1.41e-11    # I [m^4]
      mass_per_length: 0.405   # rho [kg/m]
      tip_mass: 0.66           # M_t [kg]
      hub_inertia: 0.2         # J [kg m^2]
      damping: 1.2e-4          # delta [s]

/**/flexlink_plant:
  ros__parameters:
    plant:
      clock: lockstep
    sync:
      # Flow control to the bag recorder (as in flexlink run): every message reaches the
      # bag. The plant waits for a recorder; 0 runs without one.
      recorder_window: 500
    wall:
      position: 0.16           # [m]
      stiffness: 100.0         # [N/m]
      damping: 0.0             # [N s/m]
      enabled: true
    initial:
      tip_position: 0.08       # [m]

/**/impedance_controller:
  ros__parameters:
    impedance:
      mass: 0.06               # M [kg]
      damping: 2.1             # C [N s/m]
      stiffness: 16.0          # K [N/m]
      bandwidth: 15.0          # omega_0 [rad/s]
    vibration:
      alpha: 50.0
    reaching:
      k: 0.2
      alpha: 1000.0
      beta: 500.0
    design:
      modes: 2
