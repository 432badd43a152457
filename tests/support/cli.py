"""Running the ``flexlink`` executable as a user does, and its one-line errors."""

import subprocess

from support.rosgraph import executable, REPO


def flexlink(*arguments, timeout=120, **kwargs):
    """``flexlink ARGUMENTS`` from the repository root (captured, text)."""
    return subprocess.run([executable('flexlink'), *arguments], capture_output=True, text=True,
                          timeout=timeout, cwd=kwargs.pop('cwd', REPO), **kwargs)


def assert_one_line(text, *needles):
    """``text`` is one line, without a traceback, holding every needle."""
    lines = text.strip().splitlines()
    assert len(lines) == 1, text
    assert 'Traceback' not in text
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
