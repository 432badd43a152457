"""Every cross-reference in the packages' docstrings names something that exists.

A ``:func:``/``:class:``/``:mod:``/``:meth:``/``:attr:``/``:data:``/``:exc:`` reference is
absolute (``flexlink_...``) or relative (``.module.name``: Sphinx takes it as a suffix of a full
name). Both are resolved here by importing the module and following the attributes, so a
renamed or moved module or name shows up as a failing reference, not as a stale docstring.
"""

import importlib
from pathlib import Path
import re

import pytest

SRC = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src'
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')
REFERENCE = re.compile(r':(?:func|mod|class|meth|data|attr|exc):`~?([A-Za-z_.][A-Za-z0-9_.]*)`')


def _modules():
    found = {}
    for package in PACKAGES:
        for path in sorted((SRC / package / package).rglob('*.py')):
            parts = path.relative_to(SRC / package).with_suffix('').parts
            name = '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)
            found[name] = path
    return found


MODULES = _modules()


def _follows(module_name, attributes):
    """True when ``module_name`` imports and has the attribute chain ``attributes``."""
    try:
        target = importlib.import_module(module_name)
    except ImportError:
        return False
    for attribute in attributes:
        if not hasattr(target, attribute):
            return False
        target = getattr(target, attribute)
    return True


def _resolves(reference, current):
    parts = reference.lstrip('.').split('.')
    if not reference.startswith('.'):
        if parts[0] not in PACKAGES:
            return True  # numpy, scipy, the standard library: not ours to check
        return any(_follows('.'.join(parts[:i]), parts[i:]) for i in range(len(parts), 0, -1))
    # A suffix of a full name: of a module (and names in it), or of a name in this module.
    if _follows(current, parts):
        return True
    for i in range(len(parts), 0, -1):
        suffix = '.'.join(parts[:i])
        for name in MODULES:
            if (name == suffix or name.endswith('.' + suffix)) and _follows(name, parts[i:]):
                return True
    return False


def test_the_packages_have_docstring_references_to_check():
    count = sum(len(REFERENCE.findall(path.read_text())) for path in MODULES.values())
    assert count > 300


@pytest.mark.parametrize('module', sorted(MODULES))
def test_every_docstring_reference_resolves(module):
    text = MODULES[module].read_text()
    unresolved = sorted({ref for ref in REFERENCE.findall(text)
                         if '.' in ref and not _resolves(ref, module)})
    assert unresolved == [], f'{MODULES[module].relative_to(SRC)}: {unresolved}'
