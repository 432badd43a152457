"""The unit of every series and topic field of a run, as CSV headers write it (no numpy).

Apart from :mod:`.data` (whose :class:`.data.RunData` holds the series), so that the
``flexlink`` parser can name the series of ``flexlink plot`` with their units without
importing NumPy.
"""

__all__ = ['UNITS']

#: Unit of each series and topic field, as written in CSV headers (``x [m]``).
UNITS = {'t': 's', 'theta': 'rad', 'theta_dot': 'rad/s', 'tau': 'N m', 'x': 'm', 'x_dot': 'm/s',
         'force': 'N', 'u': 'rad/s^2', 'x_d': 'm', 'x_d_dot': 'm/s', 'x_d_ddot': 'm/s^2',
         's': 'm/s', 'eta': 'N s', 'impedance_error': 'N', 'e': 'm', 'q': 'm kg^0.5',
         'q_dot': 'm kg^0.5/s', 'gains_version': '-', 'contact_unstable': '-'}
