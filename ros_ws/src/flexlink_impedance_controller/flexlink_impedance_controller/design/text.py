"""The design and its analysis as JSON-ready dicts and readable text (no rclpy).

What ``flexlink design`` prints: :func:`analysis_to_dict` / :func:`format_analysis` for the
closed loop (:mod:`.closed_loop`), :func:`limits_to_dict` / :func:`format_limits` for the limits
of the achievable impedance (:mod:`.limits`).
"""

from typing import Any, Iterable, Sequence

from flexlink_plant.model import ModalModel

from flexlink_impedance_controller.design.closed_loop import DesignAnalysis
from flexlink_impedance_controller.design.limits import contact_mode, impedance_limit, tip_zeros
from flexlink_impedance_controller.design.surface import SurfaceDesign

__all__ = ['analysis_to_dict', 'format_analysis', 'limits_to_dict', 'format_limits',
           'format_complex', 'format_radius']


def _pair(value: complex) -> list[float]:
    """A complex number as [re, im]."""
    value = complex(value)
    return [float(value.real), float(value.imag)]


def format_complex(value: complex) -> str:
    """A complex number as ``re + im j`` (6 significant digits; real numbers alone)."""
    value = complex(value)
    if value.imag == 0.0:
        return f'{value.real:.6g}'
    sign = '+' if value.imag >= 0 else '-'
    return f'{value.real:.6g} {sign} {abs(value.imag):.6g}j'


def format_radius(value: float) -> str:
    """A spectral radius for a message: 6 decimals near 1, 6 significant digits when huge."""
    return f'{value:.6f}' if abs(value) < 1e6 else f'{value:.6g}'


def analysis_to_dict(analysis: DesignAnalysis) -> dict[str, Any]:
    """JSON-ready dict of an analysis; complex numbers as [re, im]."""
    return {
        'sliding_surface': [float(c) for c in analysis.C],
        'cb': float(analysis.CB),
        'requested_poles': [_pair(p) for p in analysis.requested_poles],
        'sliding_poles': [_pair(p) for p in analysis.sliding_poles],
        'closed_loop': [{
            'contact_stiffness': r.contact_stiffness,
            'continuous_max_real': r.continuous_max_real,
            'sampled_spectral_radius': r.sampled_spectral_radius,
            'dominant_sampled_eigenvalue': _pair(r.dominant_sampled_eigenvalue),
            'stable': bool(r.stable),
        } for r in analysis.closed_loop],
        'impedance_error_max': analysis.impedance_error_max,
        'impedance_error_frequency': analysis.impedance_error_frequency,
        'control_period': analysis.control_period,
        'control_delay_steps': _delay(analysis),
        'n_plant': analysis.n_plant,
        'n_design': analysis.n_design,
    }


def _delay(analysis: DesignAnalysis) -> int:
    return analysis.settings.control_delay_steps if analysis.settings is not None else 0


def format_analysis(analysis: DesignAnalysis) -> str:
    """Readable text of an analysis."""
    lines = [f"sliding surface on z = [eta, e, e', q_1, q_1', ...] "
             f'(n_design = {analysis.n_design}, n_plant = {analysis.n_plant}):',
             '  C = [' + ', '.join(f'{c:.6g}' for c in analysis.C) + ']',
             f'  C B = {analysis.CB:.6g} m',
             'sliding eigenvalues (requested -> obtained) [rad/s]:']
    for req, got in zip(analysis.requested_poles, analysis.sliding_poles):
        lines.append(f'  {format_complex(req)}  ->  {format_complex(got)}')
    delayed = (', command applied one period late (one-step predictor)'
               if _delay(analysis) else '')
    lines.append(f'closed loop with the full plant, control period '
                 f'{analysis.control_period:g} s{delayed}:')
    for r in analysis.closed_loop:
        label = 'free motion' if r.contact_stiffness == 0.0 else \
            f'contact k_e = {r.contact_stiffness:g} N/m'
        lines.append(f'  {label}: continuous max Re = {r.continuous_max_real:.6g} 1/s, '
                     f'sampled spectral radius = {r.sampled_spectral_radius:.6f} '
                     f'(eigenvalue {format_complex(r.dominant_sampled_eigenvalue)}) -> '
                     + ('stable' if r.stable else 'UNSTABLE'))
    lines.append(f'impedance error max over (0, omega_0]: {analysis.impedance_error_max:.3e} '
                 f'at {analysis.impedance_error_frequency:.4g} rad/s')
    return '\n'.join(lines)


def limits_to_dict(design: SurfaceDesign, plant_model: ModalModel,
                   contact_stiffnesses: Sequence[float] = ()) -> dict[str, Any]:
    """JSON-ready limits of a design: zeros u -> tip, contact modes, pinned impedance error.

    Parameters
    ----------
    design : SurfaceDesign
    plant_model : ModalModel
        The plant the loop is closed with.
    contact_stiffnesses : sequence of float
        Walls [N/m] (values <= 0 skipped).

    Returns
    -------
    dict
        ``tip_zeros`` of the design model and ``plant_tip_zeros`` ([re, im] [rad/s]),
        ``non_minimum_phase_zeros`` of the design model, ``contact_modes`` (one dict per wall
        of :func:`contact_mode` on the plant), ``impedance_limit`` (:func:`impedance_limit`
        on the plant, zeros as [re, im]).
    """
    design_zeros = tip_zeros(design.model)
    limits = impedance_limit(design.settings, plant_model)
    return {
        'tip_zeros': [_pair(z) for z in design_zeros],
        'non_minimum_phase_zeros': [_pair(z) for z in design_zeros if z.real > 0.0],
        'plant_tip_zeros': [_pair(z) for z in tip_zeros(plant_model)],
        'contact_modes': [contact_mode(plant_model, k) for k in contact_stiffnesses
                          if k > 0.0 and plant_model.n_modes > 0],
        'impedance_limit': [dict(entry, zero=_pair(entry['zero'])) for entry in limits],
    }


def format_limits(limits: dict[str, Any]) -> str:
    """Readable text of :func:`limits_to_dict`."""
    def zeros(pairs: Iterable[Sequence[float]]) -> str:
        return ', '.join(format_complex(complex(*p)) for p in pairs) or 'none'

    lines = ['zeros u -> tip x of the design model [rad/s]: ' + zeros(limits['tip_zeros']),
             '  non-minimum-phase: ' + zeros(limits['non_minimum_phase_zeros']),
             'zeros u -> tip x of the plant [rad/s]: ' + zeros(limits['plant_tip_zeros'])]
    for entry in limits['impedance_limit']:
        lines.append(f'  at z = {format_complex(complex(*entry["zero"]))} any stabilising '
                     f'controller '
                     f'realises |G/G_t - 1| = {entry["pinned_error"]:.4g} (Poisson weight of '
                     f'(0, omega_0]: {entry["band_weight"]:.3f})')
    for mode in limits['contact_modes']:
        lines.append(f'contact mode, k_e = {mode["contact_stiffness"]:g} N/m (u held): '
                     f'{mode["frequency"]:.4g} rad/s, effective tip mass '
                     f'{mode["effective_mass"]:.4g} kg ({mode["wall_energy_fraction"]:.0%} of '
                     f'its strain energy in the wall; 1/sum phi_i^2 = '
                     f'{mode["tip_mass_free"]:.4g} kg)')
    return '\n'.join(lines)
