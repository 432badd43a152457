"""Type hints on the public signatures of the three packages, measured from the sources (AST).

What counts as one public function (the unit of the figure):

* a module-level ``def`` / ``async def`` whose name does not start with ``_``;
* a method (``def`` directly in the body of a class) of a public class (a module-level class,
  or a class nested in a public class, whose name does not start with ``_``) whose name does
  not start with ``_``, static and class methods included, property getters included (their
  return is their signature);
* ``__init__`` of a public class when it takes parameters besides ``self``.

Left out: nested functions and classes defined inside functions (implementation detail, not
callable from outside), other dunder methods (their signatures are fixed by the data model),
``@typing.overload`` stubs, and property setters / deleters (``@<name>.setter``: the getter
already counts for the name). Every module of the packages counts, ``__init__.py`` too.

A public function is *annotated* when every parameter (positional-only, ordinary, keyword-only,
``*args``, ``**kwargs``) except the first one of a method that is not a ``staticmethod``
(``self`` / ``cls``) carries an annotation, and the return does; ``__init__`` needs no return
annotation (as PEP 484 and mypy allow when a parameter is annotated).

The figure (annotated / public, in percent) is printed per package and overall
(``pytest -s tests/test_type_hints.py`` shows it; ``python tests/test_type_hints.py`` prints it
with the ten least annotated modules); the test asserts at least :data:`THRESHOLD` percent
overall and names the worst modules when it fails.
"""

import ast
from pathlib import Path
import sys
from typing import Iterator, NamedTuple

import pytest

SRC = Path(__file__).resolve().parents[2] / 'ros_ws' / 'src'

#: The packages measured (``ros_ws/src/<package>/<package>/``).
PACKAGES = ('flexlink_msgs_py', 'flexlink_plant', 'flexlink_impedance_controller')

#: The least share of public functions and methods, in percent, that must be fully annotated.
THRESHOLD = 90.0


class Signature(NamedTuple):
    """One public function or method as counted: where it is and whether it is annotated."""

    module: str
    qualname: str
    line: int
    annotated: bool


def _decorator_names(node: ast.FunctionDef | ast.AsyncFunctionDef) -> list[str]:
    """Dotted names of the decorators of ``node`` (a call's callee for ``@d(...)``)."""
    names = []
    for decorator in node.decorator_list:
        target = decorator.func if isinstance(decorator, ast.Call) else decorator
        names.append(ast.unparse(target))
    return names


def _is_annotated(node: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> bool:
    args = node.args
    params = [*args.posonlyargs, *args.args]
    if method and 'staticmethod' not in _decorator_names(node):
        params = params[1:]
    params += args.kwonlyargs
    params += [arg for arg in (args.vararg, args.kwarg) if arg is not None]
    if any(param.annotation is None for param in params):
        return False
    return node.returns is not None or node.name == '__init__'


def _counts(node: ast.FunctionDef | ast.AsyncFunctionDef, method: bool) -> bool:
    """Whether ``node`` is a public function or method in the sense of the module docstring."""
    decorators = _decorator_names(node)
    if any(name in ('overload', 'typing.overload') or name.endswith(('.setter', '.deleter'))
           for name in decorators):
        return False
    if node.name == '__init__':
        args = node.args
        takes = (len([*args.posonlyargs, *args.args, *args.kwonlyargs]) > 1
                 or args.vararg is not None or args.kwarg is not None)
        return method and takes
    return not node.name.startswith('_')


def _walk(body: list[ast.stmt], module: str, prefix: str, in_class: bool) -> Iterator[Signature]:
    for node in body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if _counts(node, in_class):
                yield Signature(module, prefix + node.name, node.lineno,
                                _is_annotated(node, in_class))
        elif isinstance(node, ast.ClassDef) and not node.name.startswith('_'):
            yield from _walk(node.body, module, f'{prefix}{node.name}.', True)
        elif isinstance(node, (ast.If, ast.Try)) and not in_class:
            # Definitions under ``if TYPE_CHECKING:`` / ``try: ... except ImportError:``.
            blocks = [node.body, node.orelse]
            if isinstance(node, ast.Try):
                blocks += [handler.body for handler in node.handlers] + [node.finalbody]
            for block in blocks:
                yield from _walk(block, module, prefix, in_class)


def module_signatures(path: Path, module: str) -> list[Signature]:
    """Every public function and method of one source file."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return list(_walk(tree.body, module, '', False))


def package_signatures(package: str) -> list[Signature]:
    """Every public function and method of one package, module by module."""
    base = SRC / package
    found = []
    for path in sorted((base / package).rglob('*.py')):
        module = '.'.join(path.relative_to(base).with_suffix('').parts)
        found += module_signatures(path, module)
    return found


def share(signatures: list[Signature]) -> float:
    """Annotated share of ``signatures`` in percent (100 for none)."""
    if not signatures:
        return 100.0
    return 100.0 * sum(s.annotated for s in signatures) / len(signatures)


def worst_modules(signatures: list[Signature], count: int = 10) -> list[str]:
    """The ``count`` modules with the most unannotated public functions, one line each."""
    by_module: dict[str, list[Signature]] = {}
    for signature in signatures:
        by_module.setdefault(signature.module, []).append(signature)
    ranked = sorted(by_module.items(),
                    key=lambda item: (-sum(not s.annotated for s in item[1]), item[0]))
    lines = []
    for module, found in ranked[:count]:
        missing = [s.qualname for s in found if not s.annotated]
        if missing:
            lines.append(f'{module}: {len(found) - len(missing)}/{len(found)} annotated, '
                         f'missing {", ".join(missing)}')
    return lines


def report() -> tuple[list[Signature], str]:
    """All signatures of the three packages and the figure per package and overall."""
    every = []
    lines = []
    for package in PACKAGES:
        found = package_signatures(package)
        every += found
        lines.append(f'{package}: {share(found):.1f} % '
                     f'({sum(s.annotated for s in found)}/{len(found)})')
    lines.append(f'overall: {share(every):.1f} % '
                 f'({sum(s.annotated for s in every)}/{len(every)})')
    return every, '\n'.join(lines)


def test_detector_counts_what_the_docstring_says(tmp_path):
    path = tmp_path / 'sample.py'
    path.write_text(
        'from typing import overload\n'
        'def a(x: int) -> int: ...\n'
        'def b(x) -> int: ...\n'
        'def c(x: int): ...\n'
        'def _private(x): ...\n'
        'def d(*args: int, **kwargs) -> None:\n'
        '    def nested(y): ...\n'
        '@overload\n'
        'def e(x: int) -> int: ...\n'
        'class Public:\n'
        '    def __init__(self): ...\n'
        '    def __repr__(self): ...\n'
        '    def m(self, x: int) -> int: ...\n'
        '    @staticmethod\n'
        '    def s(x) -> int: ...\n'
        '    @classmethod\n'
        '    def k(cls) -> "Public": ...\n'
        '    @property\n'
        '    def p(self): ...\n'
        '    @p.setter\n'
        '    def p(self, value): ...\n'
        '    class Inner:\n'
        '        def __init__(self, x: int): ...\n'
        'class _Hidden:\n'
        '    def m(self, x): ...\n'
        'class Other:\n'
        '    def __init__(self, x): ...\n')
    found = {s.qualname: s.annotated for s in module_signatures(path, 'sample')}
    assert found == {'a': True, 'b': False, 'c': False, 'd': False, 'Public.m': True,
                     'Public.s': False, 'Public.k': True, 'Public.p': False,
                     'Public.Inner.__init__': True, 'Other.__init__': False}


def test_public_signatures_are_annotated():
    every, figures = report()
    print(figures)
    assert every, 'no public function found: the package paths are wrong'
    if share(every) < THRESHOLD:
        pytest.fail(f'{share(every):.1f} % of public functions and methods are annotated '
                    f'(at least {THRESHOLD} % required):\n{figures}\nleast annotated modules:\n'
                    + '\n'.join(worst_modules(every)), pytrace=False)


if __name__ == '__main__':
    signatures, text = report()
    print(text)
    print('\n'.join(worst_modules(signatures, int(sys.argv[1]) if len(sys.argv) > 1 else 10)))
