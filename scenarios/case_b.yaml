name: case_b
description: >-
  Paper case (b), figures 9-14: stiff wall k_e = 1000 N/m at 0.16 m, otherwise as case (a).
  Predicted steady state (eqs. 69-71): penetration 0.2469 mm, force 0.2469 N.
duration: 5.0
plant:
  wall.position: 0.16
  wall.stiffness: 1000.0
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
    impedance.stiffness: 12.5
    impedance.bandwidth: 15.0
    vibration.alpha: 50.0
  desired:
    kind: constant
    offset_from_wall: 0.02
