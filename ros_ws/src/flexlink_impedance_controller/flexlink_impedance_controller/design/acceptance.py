"""The acceptance policy of a controller design, and the public face of the design (no rclpy).

:func:`check_design` designs the sliding surface (:mod:`.surface`), analyses it against the full
plant (:mod:`.closed_loop`) and accepts or refuses it, as the controller node does before it
accepts settings. The pieces live in their own modules of this room:

* :mod:`.placement`: generic single-input pole placement;
* :mod:`.surface`: the design model and the sliding surface;
* :mod:`.closed_loop`: the linearised loop with the full plant, continuous and sampled, and the
  realised impedance;
* :mod:`.limits`: zeros from u to the tip, the contact mode, the impedance no controller
  avoids;
* :mod:`.text`: JSON-ready dicts and readable text;
* :mod:`.errors`: :class:`DesignError`.

The derivation of what MODEL.md leaves open is in ``docs/controller.md``.
"""

from flexlink_plant.model import BeamParameters, ModalModel

from flexlink_impedance_controller.design.closed_loop import analyze_design, DesignAnalysis
from flexlink_impedance_controller.design.errors import DesignError
from flexlink_impedance_controller.design.settings import ControllerSettings
from flexlink_impedance_controller.design.surface import design_surface, SurfaceDesign
from flexlink_impedance_controller.design.text import format_complex, format_radius

__all__ = ['check_design']


def check_design(beam: BeamParameters, settings: ControllerSettings,
                 plant_model: ModalModel) -> tuple[SurfaceDesign, DesignAnalysis, list[str]]:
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
