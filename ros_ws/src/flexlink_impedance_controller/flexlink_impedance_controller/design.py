"""The acceptance policy of a controller design, and the public face of the design (no rclpy).

:func:`check_design` designs the sliding surface (:mod:`.surface`), analyses it against the full
plant (:mod:`.closed_loop`) and accepts or refuses it, as the controller node does before it
accepts settings. The pieces live in their own modules and are re-exported here:

* :mod:`.placement`: generic single-input pole placement;
* :mod:`.surface`: the design model and the sliding surface;
* :mod:`.closed_loop`: the linearised loop with the full plant, continuous and sampled, and the
  realised impedance;
* :mod:`.limits`: zeros from u to the tip, the contact mode, the impedance no controller
  avoids;
* :mod:`.design_report`: JSON-ready dicts and readable text.

The derivation of what MODEL.md leaves open is in ``docs/controller.md``.
"""

from flexlink_plant.model import BeamParameters, ModalModel

from .closed_loop import (analyze_design, assemble_sampled_loop, closed_loop_matrices,
                          ClosedLoopResult, DesignAnalysis, HeldLoop, impedance_error_peak,
                          ImpedanceErrorPeak, plant_hold, realised_impedance,
                          sampled_closed_loop)
from .design_report import (analysis_to_dict, format_analysis, format_complex, format_limits,
                            format_radius, limits_to_dict)
from .limits import contact_mode, impedance_limit, tip_zeros
from .placement import CONTROLLABILITY_TOLERANCE, DesignError, place_single_input, \
    POLE_RELATIVE_TOLERANCE
from .settings import ControllerSettings
from .surface import (CB_RELATIVE_TOLERANCE, design_model_matrices, design_surface,
                      impedance_roots, requested_sliding_poles, surface_input_gain, surface_on,
                      surface_transform, SurfaceDesign)

__all__ = ['DesignError', 'SurfaceDesign', 'ClosedLoopResult', 'DesignAnalysis',
           'design_model_matrices', 'requested_sliding_poles', 'impedance_roots',
           'place_single_input', 'surface_input_gain', 'surface_transform', 'surface_on',
           'design_surface', 'closed_loop_matrices', 'sampled_closed_loop',
           'assemble_sampled_loop', 'plant_hold', 'HeldLoop', 'realised_impedance',
           'ImpedanceErrorPeak', 'impedance_error_peak', 'analyze_design', 'analysis_to_dict',
           'format_analysis', 'check_design', 'tip_zeros', 'contact_mode', 'impedance_limit',
           'limits_to_dict', 'format_limits', 'CB_RELATIVE_TOLERANCE',
           'POLE_RELATIVE_TOLERANCE', 'CONTROLLABILITY_TOLERANCE']


def check_design(beam: BeamParameters, settings: ControllerSettings,
                 plant_model: ModalModel) -> tuple:
    """Design and validate, as the controller node does before accepting settings.

    Returns
    -------
    design : SurfaceDesign
    analysis : DesignAnalysis
        Checked against ``settings.validation_contact_stiffness``.
    warnings : list of str
        Contact instabilities when ``settings.validation_strict`` is False.

    Raises
    ------
    DesignError
        C B near zero, unplaceable poles, unstable sampled free-motion loop, or (strict)
        an unstable sampled contact loop; the message names the eigenvalue and condition.
    """
    design = design_surface(beam, settings)
    analysis = analyze_design(design, plant_model, settings.validation_contact_stiffness)
    free = analysis.free
    T = settings.control_period
    at = f'control.period = {T:g} s'
    if settings.control_delay_steps:
        at += f' with control.delay_steps = {settings.control_delay_steps}'
    if not free.stable:
        raise DesignError(f'sampled free-motion closed loop unstable at {at}: spectral radius '
                          f'{format_radius(free.sampled_spectral_radius)} >= 1 '
                          f'(eigenvalue {format_complex(free.dominant_sampled_eigenvalue)}); '
                          f'continuous max Re = {free.continuous_max_real:.6g} 1/s')
    warnings = []
    for r in analysis.closed_loop[1:]:
        if r.stable:
            continue
        message = (f'sampled contact closed loop unstable for k_e = {r.contact_stiffness:g} '
                   f'N/m at {at}: spectral radius '
                   f'{format_radius(r.sampled_spectral_radius)} >= 1 (eigenvalue '
                   f'{format_complex(r.dominant_sampled_eigenvalue)})')
        if settings.validation_strict:
            raise DesignError(message + '; set validation.strict = false to accept')
        warnings.append(message)
    return design, analysis, warnings
