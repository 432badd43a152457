name: case_a_tuned
description: >-
  Paper case (a) (soft wall k_e = 100 N/m at 0.16 m, the paper's free and contact impedance targets,
  reaching gains and trajectory) with the vibration poles chosen by flexlink tune in place of
  the paper's rule -alpha_v zeta_i omega_i +/- j omega_i: -2.4233 +/- 6.9636j and
  -10.067 +/- 3.3763j in both gain sets (flexlink tune scenarios/case_a.yaml, seed 0, impedance
  error bound 1.3; case (b) has the same gain sets and walls, so the same problem). Worst-case
  sampled margin 0.123 1/s over both gain sets, free motion and 100, 1000 and 10,000 N/m, and
  tip mass and EI +/- 10 %. Predicted steady state (eqs. 69-71): penetration 2.222 mm, force 0.2222 N.
duration: 40.0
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
    vibration.poles: [-2.4233, 6.9636, -10.067, 3.3763]
    reaching.k: 0.2
    reaching.alpha: 1000.0
    reaching.beta: 500.0
    validation.contact_stiffness: [100.0, 1000.0, 10000.0]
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
    vibration.poles: [-2.4233, 6.9636, -10.067, 3.3763]
  desired:
    kind: constant
    offset_from_wall: 0.02
