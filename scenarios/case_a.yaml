name: case_a
description: >-
  Paper case (a), figures 3-8: soft wall k_e = 100 N/m at 0.16 m. Free ramp x_d = 0.08 + 0.05 t
  with M=0.06 C=2.1 K=16; at contact (force-detected) the contact impedance M=0.06 C=1.8 K=12.5
  and x_d = wall + 0.02 m. Predicted steady state (eqs. 69-71): penetration 2.222 mm, force
  0.2222 N.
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
