"""The README is a front door: short, with a table of contents, in the order a new user needs
it (what it is and a picture, the set-up, a five-minute user path, links), the paper named by
its full title where the README first mentions it. The reference material lives in docs/
(every docs page linked from the README: tests/test_docs_links.py)."""

from __future__ import annotations

import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
README = REPO / 'README.md'
# "Under about 200 lines" (issue 24): the reference goes to docs/, not here.
MAX_LINES = 200
PAPER_TITLE = ('Impedance Control of a Flexible Link Robot for Constrained and Unconstrained '
               'Maneuvers Using Sliding Mode Control (SMC) Method')
# The sections, in this order.
SECTIONS = ['Contents', 'Set-up', 'Five minutes with flexlink', 'Documentation']
# What the user path shows, each in a shell block of its own step.
USER_PATH = ['flexlink batch', 'flexlink run', 'flexlink design', 'flexlink sweep',
             'flexlink tune', 'flexlink plot', 'flexlink watch']


def _text() -> str:
    return README.read_text(encoding='utf-8')


def _sections(text: str) -> list[str]:
    """The level-2 headings outside code blocks, in order."""
    headings, fence = [], False
    for line in text.split('\n'):
        if line.startswith('```'):
            fence = not fence
        elif not fence and line.startswith('## '):
            headings.append(line[3:].strip())
    return headings


def test_the_readme_is_short() -> None:
    lines = _text().count('\n')
    assert lines <= MAX_LINES, f'README.md has {lines} lines (at most {MAX_LINES})'


def test_the_sections_come_in_the_user_order() -> None:
    assert _sections(_text()) == SECTIONS


def test_a_picture_comes_before_the_set_up() -> None:
    text = _text()
    picture = re.search(r'!\[[^\]]+\]\(docs/images/[^)]+\.png\)', text)
    assert picture is not None
    assert picture.start() < text.index('\n## Set-up')


def test_the_paper_is_named_by_its_full_title_at_its_first_mention() -> None:
    flat = re.sub(r'\s+', ' ', _text().replace('*', ''))
    assert PAPER_TITLE in flat
    assert flat.index(PAPER_TITLE) < flat.lower().index('paper')


def test_the_contents_link_every_section_and_step() -> None:
    text = _text()
    contents = text.split('\n## Contents', 1)[1].split('\n## ', 1)[0]
    linked = set(re.findall(r'\]\(#([^)]+)\)', contents))
    headings = re.findall(r'^#{2,3} (.+)$', text.split('\n## Contents', 1)[1], re.M)
    wanted = {re.sub(r'[^\w\- ]', '', h.strip().lower()).replace(' ', '-') for h in headings}
    assert wanted - {'contents'} <= linked, sorted(wanted - linked)


def test_the_user_path_shows_each_command() -> None:
    path = _text().split('\n## Five minutes with flexlink', 1)[1].split('\n## ', 1)[0]
    blocks = '\n'.join(re.findall(r'```sh\n(.*?)```', path, re.S))
    missing = [command for command in USER_PATH if command not in blocks]
    assert missing == []
