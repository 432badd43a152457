"""Synthetic runs with known answers, for the tests of the run analysis (no simulation).

:func:`synthetic_run` is a case (a)-like run written in closed form: a ramp to the wall,
contact at 1.6 s and an exponential approach to the steady state of eqs. 69-71, with a first
mode that rings at known frequencies and decay rates; the metrics, the claims and the report
are checked against those numbers.
"""

from pathlib import Path

import numpy as np
import yaml

from flexlink_impedance_controller.runs.data import RunData

SCENARIO_DIR = Path(__file__).resolve().parents[2] / 'scenarios'
STEP_S = 0.001
WALL = 0.16
CONTACT_T = 1.6


def scenario_document(name='case_a'):
    """The scenario file ``scenarios/<name>.yaml`` as a mapping."""
    return yaml.safe_load((SCENARIO_DIR / f'{name}.yaml').read_text())


def synthetic_run(k_e=100.0, stiffness=12.5, decay_rate=3.0, tracking_offset=0.0,
                  steady_scale=1.0, name='case_a', n_modes=2, duration=5.0):
    """Ramp to the wall, contact at 1.6 s, exponential settling to the eq. 69-71 state; q_1
    rings at 25 rad/s decaying at 2 1/s in free motion, at 20 rad/s and ``decay_rate`` in
    contact, and the tip rings with it (1e-6 m) in free motion."""
    t = np.arange(0.0, duration + STEP_S / 2, STEP_S)
    depth = 0.02
    penetration = steady_scale * stiffness * depth / (stiffness + k_e)
    free = t < CONTACT_T
    after = t - CONTACT_T
    ringing = np.exp(-2.0 * t) * np.sin(25.0 * t)
    x_d = np.where(t < CONTACT_T + 0.012, 0.08 + 0.05 * t, WALL + depth)
    x = np.where(free, 0.08 + 0.05 * t - tracking_offset + 1e-6 * ringing,
                 WALL + penetration * (1.0 - np.exp(-30.0 * np.clip(after, 0, None))))
    x[free & (x > WALL)] = WALL
    force = np.clip(k_e * (x - WALL), 0.0, None)
    q = np.zeros((t.size, n_modes))
    q1_final = 0.001
    q[:, 0] = np.where(free, 0.002 * ringing,
                       q1_final + 0.01 * np.exp(-decay_rate * np.clip(after, 0, None))
                       * np.cos(20.0 * after))
    if n_modes > 1:
        q[:, 1] = 1e-4 * np.exp(-t) * np.sin(50 * t)
    document = scenario_document(name)
    document['plant']['wall.stiffness'] = k_e
    document['contact']['gains']['impedance.stiffness'] = stiffness
    return RunData(t=t, theta=x / 0.9, theta_dot=np.gradient(x, t) / 0.9, q=q,
                   q_dot=np.gradient(q, t, axis=0), x=x, x_dot=np.gradient(x, t), force=force,
                   u=np.sin(t), x_d=x_d,
                   events=[{'time_s': CONTACT_T + 0.012, 'what': 'contact_desired',
                            'accepted': 'true', 'reason': 'force'}],
                   metadata={'scenario': document})


def by_id(claim_list):
    """The claims of :func:`~flexlink_impedance_controller.analysis.claims.claims` by id."""
    return {c['id']: c for c in claim_list}


def without_samples(run, keep, gaps):
    """``run`` with only the samples in ``keep``, the missing ranges named as bag gaps."""
    return RunData(t=run.t[keep], theta=run.theta[keep], theta_dot=run.theta_dot[keep],
                   q=run.q[keep], q_dot=run.q_dot[keep], x=run.x[keep], x_dot=run.x_dot[keep],
                   force=run.force[keep], u=run.u[keep], x_d=run.x_d[keep], events=run.events,
                   metadata=dict(run.metadata, gaps=gaps))
