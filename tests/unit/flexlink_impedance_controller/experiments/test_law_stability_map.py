"""experiments/law_stability_map.py: the stability map of a law that gives its linear form."""


import math

import pytest

from flexlink_examples.hub_impedance import FORCE_FEEDBACK
from flexlink_impedance_controller.control.core import ControllerCore
from flexlink_impedance_controller.design.settings import CONTROLLER_NODE_SPECS, ControllerSettings
from flexlink_impedance_controller.experiments.stability_map import run_sweep
from flexlink_impedance_controller.experiments.law_stability_map import LawSweepEvaluator
from flexlink_plant.model import BeamParameters
from support.laws import EXAMPLE

OWN = FORCE_FEEDBACK.name
DEFAULTS = {spec.name: spec.default for spec in CONTROLLER_NODE_SPECS}


def test_the_stability_map_of_a_linear_law_is_its_linear_check():
    values = {**DEFAULTS, 'controller.law': 'collocated_pd', 'validation.strict': False}
    settings = ControllerSettings.from_values(values)
    beam = BeamParameters.from_values(values)
    result = run_sweep(beam, settings, 4, (100.0, 1000.0), axes='kc', points=8,
                       ranges=((5.0, 20.0), (1.0, 3.0)), processes=1, law_values=values)
    assert result.law == 'collocated_pd' and not result.refused
    for i2, damping in enumerate(result.second):
        for i1, stiffness in enumerate(result.first):
            core = ControllerCore({**values, 'impedance.stiffness': float(stiffness),
                                   'impedance.damping': float(damping),
                                   'validation.contact_stiffness': [100.0, 1000.0]})
            free, k100, k1000 = core.analysis.spectral_radii
            assert result.free_radius[i2, i1] == pytest.approx(free, rel=1e-12)
            assert result.radius[0, i2, i1] == pytest.approx(k100, rel=1e-12)
            assert result.radius[1, i2, i1] == pytest.approx(k1000, rel=1e-12)
    # A point the law refuses is recorded with the law's reason (no force feedback, no
    # hub damping: the example's check refuses C = 0).
    evaluator = LawSweepEvaluator({**values, 'controller.law': EXAMPLE, OWN: 1.0}, 4,
                                  (100.0,))
    free, radii, reason = evaluator.spectral_radii(0.06, 0.0, 16.0)
    assert math.isnan(free) and math.isnan(radii[0])
    assert reason.startswith('impedance.damping = 0.0 refused by hub_impedance')
