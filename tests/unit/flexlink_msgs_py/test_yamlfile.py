"""Tests of the hostile-YAML reader (yamlfile.py)."""

import pytest

from flexlink_msgs_py.errors import InputError
from flexlink_msgs_py.yamlfile import MAX_BYTES, parse_yaml, read_yaml


class _OwnError(InputError):
    """A caller's error type."""


def test_a_file_is_read_as_its_document_and_text(tmp_path):
    path = tmp_path / 'a.yaml'
    text = 'name: caf\u00e9\nvalues: [1, 2.5]\nnested: {a: {b: true}}\n'
    path.write_text(text, encoding='utf-8')
    document, read = read_yaml(path, 'scenario file')
    assert document == {'name': 'caf\u00e9', 'values': [1, 2.5], 'nested': {'a': {'b': True}}}
    assert read == text


@pytest.mark.parametrize('text, needle', [
    ('a: 1\nb: 2\na: 3\n', "line 3, column 1: key 'a' given twice"),
    ('top:\n  x: 1\n  x: 1\n', "line 3, column 3: key 'x' given twice"),
    ('a: [1, 2\n', 'is not valid YAML (line 2, column 1:'),
    ('? [1, 2]\n: 3\n', 'line 1, column 3: a list as a key (keys are names or numbers)'),
    ('a: 1\n? {x: 1}\n: 2\n', 'line 2, column 3: a mapping as a key (keys are names or numbers)'),
])
def test_a_repeated_key_or_bad_yaml_names_the_place(tmp_path, text, needle):
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_yaml(path, 'scenario file')
    message = str(info.value)
    assert message.startswith(f'{path}: scenario file is not valid YAML')
    assert needle in message and '\n' not in message


def test_the_same_key_in_two_mappings_is_allowed():
    assert parse_yaml('a: {x: 1}\nb: {x: 2}\n', 'text', 'data') == {'a': {'x': 1}, 'b': {'x': 2}}


def test_python_tags_are_refused_as_a_safe_loader_does():
    with pytest.raises(InputError, match='not valid YAML'):
        parse_yaml('!!python/object/apply:os.system ["true"]\n', 'text', 'data')


def test_only_text_is_parsed():
    with pytest.raises(InputError, match='field: data must be text, found bytes'):
        parse_yaml(b'a: 1', 'field', 'data')


def test_a_folder_a_missing_file_a_large_file_and_bad_bytes_are_refused(tmp_path):
    with pytest.raises(_OwnError, match='it is a folder'):
        read_yaml(tmp_path, 'parameter file', _OwnError)
    with pytest.raises(_OwnError, match=r'missing.yaml: cannot read parameter file \(No such '):
        read_yaml(tmp_path / 'missing.yaml', 'parameter file', _OwnError)
    large = tmp_path / 'large.yaml'
    large.write_text('a: ' + 'x' * 20 + '\n')
    with pytest.raises(_OwnError, match='parameter file of 24 bytes refused: at most 10 bytes'):
        read_yaml(large, 'parameter file', _OwnError, limit=10)
    assert read_yaml(large, 'parameter file', _OwnError, limit=24)[0] == {'a': 'x' * 20}
    latin = tmp_path / 'latin.yaml'
    latin.write_bytes(b'name: caf\xe9\n')
    with pytest.raises(_OwnError, match=r'is not UTF-8 text \(byte 9\)'):
        read_yaml(latin, 'parameter file', _OwnError)
    assert MAX_BYTES == 1 << 20
