"""Reading a user's YAML file as hostile input: one reader for scenarios and parameter files.

:func:`read_yaml` refuses, with one line naming the file, a file that cannot be read, is a
folder, is larger than a limit, is not UTF-8, is not valid YAML (with the line and column), or
repeats a key in one mapping (PyYAML would silently keep the last one).
"""

from pathlib import Path
from typing import Any

import yaml

from flexlink_msgs_py.errors import InputError

__all__ = ['read_yaml', 'parse_yaml', 'MAX_BYTES']

#: Largest YAML file read [bytes]; scenarios and parameter files are a few kB.
MAX_BYTES = 1 << 20


class _UniqueKeyLoader(yaml.SafeLoader):  # type: ignore[misc]  # PyYAML ships no types
    """SafeLoader that refuses a key given twice in one mapping."""


def _construct_mapping(loader: Any, node: Any, deep: bool = False) -> Any:
    seen = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            duplicate = key in seen
        except TypeError:
            # (a key being constructed is still empty: name its kind, not its value)
            kind = 'a list' if isinstance(key_node, yaml.SequenceNode) else 'a mapping'
            raise yaml.constructor.ConstructorError(
                None, None, f'{kind} as a key (keys are names or numbers)',
                key_node.start_mark) from None
        if duplicate:
            raise yaml.constructor.ConstructorError(
                None, None, f'key {key!r} given twice', key_node.start_mark)
        seen.add(key)
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG,
                                 _construct_mapping)


def _yaml_reason(error: Any) -> str:
    mark = getattr(error, 'problem_mark', None)
    problem = getattr(error, 'problem', None) or str(error)
    where = f'line {mark.line + 1}, column {mark.column + 1}: ' if mark is not None else ''
    return ' '.join(f'{where}{problem}'.split())


def parse_yaml(text: str, source: str | Path, what: str,
               error: type[Exception] = InputError) -> Any:
    """Parse YAML ``text`` with the rules of :func:`read_yaml`; return the document.

    Parameters
    ----------
    text : str
    source : str
        Where the text comes from, the message's first word (a file, a field of one).
    what : str
        What the text is, for messages.
    error : type
        The :class:`~flexlink_msgs_py.errors.InputError` subclass to raise.
    """
    if not isinstance(text, str):
        raise error(f'{source}: {what} must be text, found {type(text).__name__}')
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader)
    except yaml.YAMLError as failure:
        raise error(f'{source}: {what} is not valid YAML ({_yaml_reason(failure)})') from None


def read_yaml(path: str | Path, what: str, error: type[Exception] = InputError,
              limit: int = MAX_BYTES) -> tuple[Any, str]:
    """Read and parse a YAML file; return ``(document, text)``.

    Parameters
    ----------
    path : str or path-like
    what : str
        What the file is, for messages (``scenario file``, ``parameter file``).
    error : type
        The :class:`~flexlink_msgs_py.errors.InputError` subclass to raise.
    limit : int
        Largest file read [bytes].

    Raises
    ------
    InputError
        (of type ``error``) naming the file and the reason, in one line.
    """
    path = Path(path)
    try:
        if path.is_dir():
            raise error(f'{path}: cannot read {what}: it is a folder')
        size = path.stat().st_size
        if size > limit:
            raise error(f'{path}: {what} of {size} bytes refused: at most {limit} bytes')
        data = path.read_bytes()
    except OSError as failure:
        raise error(f'{path}: cannot read {what} ({failure.strerror})') from None
    try:
        text = data.decode('utf-8')
    except UnicodeDecodeError as failure:
        raise error(f'{path}: {what} is not UTF-8 text (byte {failure.start})') from None
    return parse_yaml(text, path, what, error), text
