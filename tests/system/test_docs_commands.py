"""The docs' commands run as written: every shell block of README.md and docs/*.md marked
runnable is run from a fresh shell, in document order, and must exit 0.

A block is marked by the line ``<!-- runnable -->`` (an HTML comment: GitHub renders nothing)
directly before its ```` ```sh ```` or ```` ```bash ```` fence. Each block runs in its own
``bash -e`` started with the environment of a new terminal (no virtualenv active, no flexlink
on PATH), in a scratch folder that holds the repository's files as links (so the run folders
the commands write land there, not in the checkout). The README's set-up sources the
virtualenv itself; every block after it (and every block of docs/*.md) is run after exactly
the line the set-up says to source, as a reader who followed the set-up has done.

Mark only blocks that finish in seconds: the whole module should stay under about a minute.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
MARKER = '<!-- runnable -->'
# Any line that starts like a marker must be one exactly (a misspelt marker is an error,
# not a block silently left out).
_MARKER_LIKE = re.compile(r'^\s*<!--\s*runnable', re.IGNORECASE)
_FENCE = re.compile(r'^(`{3,}|~{3,})\s*(\S*)')
SHELLS = ('sh', 'bash')
# What the README's set-up says to source for flexlink on PATH.
ACTIVATE = '. .venv/bin/activate'
# The README has at least this many runnable blocks (so the test cannot pass on none).
MIN_README_BLOCKS = 2
# A guard against a hanging block, not a speed check [s].
BLOCK_TIMEOUT_S = 300.0
# Repository entries left out of the scratch folder: outputs and version control.
_NOT_LINKED = {'.git', 'runs', 'ros_ws'}
# Environment of the test process a new terminal would not have.
_NOT_INHERITED = ('VIRTUAL_ENV', 'PYTHONHOME', 'PYTHONPATH', 'MAKEFLAGS', 'MFLAGS',
                  'MAKELEVEL', 'MAKEOVERRIDES', 'PYTEST_CURRENT_TEST', 'PYTEST_XDIST_WORKER',
                  'AMENT_PREFIX_PATH')


class MarkerError(ValueError):
    """A runnable marker that marks no shell block."""


@dataclass(frozen=True)
class Block:
    """One runnable shell block of a Markdown file.

    Attributes
    ----------
    source : str
        File name relative to the repository root.
    line : int
        1-based line number of the opening fence.
    text : str
        The block's lines, without the fences.
    """

    source: str
    line: int
    text: str

    @property
    def name(self) -> str:
        """``file:line`` of the opening fence."""
        return f'{self.source}:{self.line}'


def runnable_blocks(text: str, source: str) -> list[Block]:
    """The blocks of a Markdown text marked runnable, in document order.

    Parameters
    ----------
    text : str
        The Markdown text.
    source : str
        Its file name, for the blocks and the errors.

    Returns
    -------
    list of Block
        Every shell block preceded by the marker line.

    Raises
    ------
    MarkerError
        For a marker (or a line that starts like one) not directly followed by a ``sh`` or
        ``bash`` fence, or a marked block whose fence is never closed.
    """
    lines = text.split('\n')
    blocks: list[Block] = []
    fence: str | None = None  # the opening fence of the code block we are in
    for number, line in enumerate(lines, start=1):
        stripped = line.strip()
        match = _FENCE.match(stripped)
        if fence is not None:
            if match and match.group(1).startswith(fence) and not match.group(2):
                fence = None
            continue
        if match:
            fence = match.group(1)
            continue
        if not _MARKER_LIKE.match(line):
            continue
        where = f'{source}:{number}'
        if stripped != MARKER:
            raise MarkerError(f'{where}: {stripped!r} is not the runnable marker {MARKER!r}')
        following = lines[number].strip() if number < len(lines) else ''
        opening = _FENCE.match(following)
        if not opening or opening.group(2) not in SHELLS:
            raise MarkerError(f'{where}: {MARKER} must be directly followed by a fence of '
                              f'{" or ".join(SHELLS)}, found {following!r}')
        body: list[str] = []
        for inner in lines[number + 1:]:
            closing = _FENCE.match(inner.strip())
            if closing and closing.group(1).startswith(opening.group(1)) \
                    and not closing.group(2):
                break
            body.append(inner)
        else:
            raise MarkerError(f'{where}: the marked block is never closed')
        blocks.append(Block(source, number + 1, '\n'.join(body)))
    return blocks


def doc_files() -> list[Path]:
    """README.md and docs/*.md, the files whose runnable blocks are run."""
    return [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]


def all_blocks() -> list[Block]:
    """Every runnable block of :func:`doc_files`, file by file in document order."""
    return [block for path in doc_files()
            for block in runnable_blocks(path.read_text(encoding='utf-8'),
                                         str(path.relative_to(REPO)))]


def sources_venv(block: Block) -> bool:
    """Whether a line of the block is the set-up's source line (a trailing comment aside)."""
    return any(line.split('#')[0].strip() == ACTIVATE for line in block.text.split('\n'))


def needs_activate(block: Block, blocks: list[Block]) -> bool:
    """Whether the block runs after the README's set-up: every block but those of the README
    up to and including the first one that sources the virtualenv."""
    if block.source != 'README.md':
        return True
    readme = [b for b in blocks if b.source == 'README.md']
    setup = next((i for i, b in enumerate(readme) if sources_venv(b)), None)
    return setup is None or readme.index(block) > setup


def fresh_environment() -> dict[str, str]:
    """The environment of a new terminal on this machine: this process's, without the
    virtualenv (its variables and its ``bin`` on PATH) and without make's or pytest's state;
    the ROS domain of the test session is kept."""
    env = {key: value for key, value in os.environ.items() if key not in _NOT_INHERITED}
    venv_bins = {str(REPO / '.venv' / 'bin')}
    if os.environ.get('VIRTUAL_ENV'):
        venv_bins.add(str(Path(os.environ['VIRTUAL_ENV']) / 'bin'))
    path = [entry for entry in env.get('PATH', '').split(os.pathsep)
            if entry and os.path.realpath(entry) not in {os.path.realpath(b) for b in venv_bins}]
    env['PATH'] = os.pathsep.join(path or ['/usr/local/bin', '/usr/bin', '/bin'])
    return env


def run_shell(script: str, cwd: Path, timeout_s: float = BLOCK_TIMEOUT_S) \
        -> subprocess.CompletedProcess[str]:
    """Run a script in ``bash -e`` with :func:`fresh_environment`, in its own process group
    (killed as a whole on the timeout)."""
    process = subprocess.Popen(['bash', '-e', '-c', script], cwd=cwd, env=fresh_environment(),
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        output, _ = process.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        output, _ = process.communicate()
        pytest.fail(f'still running after {timeout_s} s:\n{script}\n--- output ---\n'
                    f'{output[-4000:]}')
    return subprocess.CompletedProcess(process.args, process.returncode, output)


def make_workdir(root: Path) -> Path:
    """A folder that holds the repository's entries as links (the venv and the sources are
    the checkout's; what the commands write stays in the folder).

    ``ros_ws`` is a folder of its own linking to ``ros_ws/src``, so a colcon build in a block
    writes into the scratch folder too.
    """
    root.mkdir(parents=True, exist_ok=True)
    for entry in REPO.iterdir():
        if entry.name not in _NOT_LINKED:
            (root / entry.name).symlink_to(entry)
    (root / 'ros_ws').mkdir()
    (root / 'ros_ws' / 'src').symlink_to(REPO / 'ros_ws' / 'src')
    return root


BLOCKS = all_blocks()


@pytest.fixture(scope='module')
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One scratch folder for the module: the blocks of a file run in it in order, as a
    reader runs them in one checkout."""
    if not (REPO / '.venv' / 'bin' / 'python').exists():
        pytest.fail('no .venv at the repository root: run make venv')
    up_to_date = subprocess.run(['make', '-q', '.venv/.installed'], cwd=REPO,
                                env=fresh_environment(), capture_output=True)
    if up_to_date.returncode != 0:
        pytest.fail('.venv is older than requirements.txt, constraints.txt or a setup file: '
                    'run make venv')
    return make_workdir(tmp_path_factory.mktemp('docs') / 'checkout')


# --- the marker parser ----------------------------------------------------------------------

def test_marked_blocks_are_found_in_order() -> None:
    text = '\n'.join(['# t', MARKER, '```sh', 'echo one', 'echo two', '```', 'prose',
                      '```sh', 'not marked', '```', MARKER, '```bash', 'echo three', '```'])
    blocks = runnable_blocks(text, 't.md')
    assert [(b.line, b.text) for b in blocks] == [(3, 'echo one\necho two'), (12, 'echo three')]


@pytest.mark.parametrize('text, message', [
    ([MARKER, '', '```sh', 'true', '```'], 'must be directly followed'),
    ([MARKER, 'prose'], 'must be directly followed'),
    ([MARKER, '```python', 'pass', '```'], 'must be directly followed'),
    ([MARKER, '```', 'true', '```'], 'must be directly followed'),
    ([MARKER], 'must be directly followed'),
    ([MARKER, '```sh', 'true'], 'never closed'),
    (['<!--runnable-->', '```sh', 'true', '```'], 'is not the runnable marker'),
    (['<!-- Runnable: slow -->', '```sh', 'true', '```'], 'is not the runnable marker'),
])
def test_a_marker_that_marks_no_shell_block_is_an_error(text: list[str], message: str) -> None:
    with pytest.raises(MarkerError, match=message):
        runnable_blocks('\n'.join(['prose', *text]), 't.md')


def test_a_marker_inside_a_code_block_or_quoted_is_no_marker() -> None:
    text = '\n'.join(['````md', MARKER, '```sh', 'false', '```', '````',
                      f'Mark a block with `{MARKER}`.'])
    assert runnable_blocks(text, 't.md') == []


# --- the docs -------------------------------------------------------------------------------

@pytest.mark.parametrize('path', doc_files(), ids=lambda p: p.name)
def test_every_marker_of_the_docs_marks_a_block(path: Path) -> None:
    runnable_blocks(path.read_text(encoding='utf-8'), path.name)


def test_the_readme_has_runnable_blocks() -> None:
    readme = [b for b in BLOCKS if b.source == 'README.md']
    assert len(readme) >= MIN_README_BLOCKS, [b.name for b in readme]


def test_the_readme_setup_sources_the_venv_in_a_runnable_block() -> None:
    """The set-up section's runnable blocks come first among the README's and one of them
    sources the venv (so every later block may use flexlink)."""
    text = (REPO / 'README.md').read_text(encoding='utf-8')
    start = text.index('\n## Set-up')
    end = text.index('\n## ', start + 1)
    setup = runnable_blocks(text[start:end], 'README.md')
    assert any(sources_venv(b) for b in setup), setup
    readme = [b for b in BLOCKS if b.source == 'README.md']
    assert [b.text for b in readme[:len(setup)]] == [b.text for b in setup]


def test_make_venv_says_what_to_source(workdir: Path) -> None:
    result = run_shell('make --no-print-directory venv', REPO)
    assert result.returncode == 0, result.stdout
    assert f'    {ACTIVATE}\n' in result.stdout, result.stdout


def test_a_fresh_shell_has_no_flexlink_until_it_sources_the_venv(workdir: Path) -> None:
    """The blocks' shells are fresh: without the set-up's line flexlink is not found (so a
    block that forgets it fails), with it the venv's flexlink is."""
    bare = run_shell('command -v flexlink', workdir)
    assert bare.returncode != 0, bare.stdout
    sourced = run_shell(f'{ACTIVATE}\ncommand -v flexlink', workdir)
    assert sourced.returncode == 0, sourced.stdout
    assert Path(sourced.stdout.strip()).parent.resolve() == (REPO / '.venv' / 'bin').resolve()


@pytest.mark.parametrize('block', BLOCKS, ids=lambda b: b.name)
def test_runnable_block_exits_0(block: Block, workdir: Path) -> None:
    script = f'{ACTIVATE}\n{block.text}' if needs_activate(block, BLOCKS) else block.text
    result = run_shell(script, workdir)
    assert result.returncode == 0, (
        f'{block.name} exited {result.returncode}:\n{script}\n--- output (last 4000 chars) ---\n'
        f'{result.stdout[-4000:]}')
