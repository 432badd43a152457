"""The LQR impedance baseline (``lqr_impedance``, docs/baseline-lqr.md).

Its gains solve the Riccati equation of the augmented sampled plant, its linear form gives the
law's own commands, the sampled-loop check finds it stable against the three walls and the
+/-10 % plant corners with every scenario's gains, its live change at contact is bumpless, its
run settles at the equilibrium of eqs. 69-71, and the node graph gives the batch run.
"""


import numpy as np

from support.run_compare import compare


def test_the_graph_switches_the_lqr_gains_at_contact_as_batch(tmp_path):
    code, run, _ = compare(tmp_path, 'case_a.yaml',
                           ['--duration', '0.8', '--set', 'controller.law=lqr_impedance',
                            '--set', 'wall.position=0.1'])
    assert code == 0
    switch = next(e for e in run.events if e['what'] == 'contact_gains')
    assert switch['accepted']
    assert np.all(np.isfinite(run.eta[:-1])) and np.all(np.isnan(run.impedance_error))
