name: case_c_k8
description: >-
  Paper case (c), figures 15-20, contact stiffness K = 8 N/m. The paper does not state the wall
  stiffness of case (c); this file uses k_e = 100 N/m (the case (a) wall, the one where the
  paper reports stable contact). Predicted steady state: penetration 1.481 mm, force 0.1481 N.
duration: 5.0
plant:
  wall.position: 0.16
  wall.stiffness: 100.0
  wall.damping: 0.0
  wall.enabled: true
  initial.tip_position: 0.08
free:
  gains:
    impedance.mass: 0.06
    impedance.damping: 2.1
    impedance.stiffness: 16.0
    impedance.bandwidth: 15.0
    vibration.alpha: 50.0
    reaching.k: 0.2
    reaching.alpha: 1000.0
    reaching.beta: 500.0
    # The controller's check finds the contact set below (K = 8) unstable against this wall
    # at T_c = 1 ms (sampled spectral radius 1.0010, a slowly growing 12 rad/s oscillation).
    # With strict validation the switch would be refused and the run would end at contact;
    # here it is accepted with a warning (logged and flagged in controller_state), so the run
    # shows what the paper's gains do.
    validation.strict: false
  desired:
    kind: ramp
    start: 0.08
    rate: 0.05
contact:
  detect:
    force_threshold: 0.05
    debounce_steps: 3
  gains:
    impedance.mass: 0.06
    impedance.damping: 1.8
    impedance.stiffness: 8.0
    impedance.bandwidth: 15.0
    vibration.alpha: 50.0
  desired:
    kind: constant
    offset_from_wall: 0.02
