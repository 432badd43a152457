"""Example control laws for flexlink (docs/writing-a-controller.md).

Importable after ``make venv`` (the set-up puts ``examples/`` on the virtualenv's path); run one
with ``--set controller.law=flexlink_examples.hub_impedance:HubImpedanceLaw``.
"""
