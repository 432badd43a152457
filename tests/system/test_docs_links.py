"""The docs' links resolve: every relative link and image of README.md and docs/*.md names a
file or folder of the repository, and a ``#fragment`` names a heading of the Markdown file it
points into (GitHub's anchors: the heading's text lower-cased, punctuation dropped, spaces as
hyphens, a repeated heading numbered ``-1``, ``-2``, ...).

Links inside fenced code blocks and inline code are text, not links, and are not checked;
absolute URLs (``https:``, ``mailto:``, ...) are not followed.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
_FENCE = re.compile(r'^\s*(`{3,}|~{3,})')
_CODE_SPAN = re.compile(r'(`+)(?:.+?)\1')
# [text](target) and ![alt](target); the target ends at the first space (a title may follow)
# or at the closing parenthesis. Nested brackets in the text, one level deep, are allowed.
_INLINE_LINK = re.compile(r'!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]'
                          r'\(\s*<?([^)\s>]*)>?(?:\s+"[^"]*")?\s*\)')
# [label]: target
_REFERENCE = re.compile(r'^\s{0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+.*)?$')
_HEADING = re.compile(r'^\s{0,3}(#{1,6})\s+(.*?)\s*#*\s*$')
_SCHEME = re.compile(r'^[A-Za-z][A-Za-z0-9+.-]*:')


def prose_lines(text: str) -> list[tuple[int, str]]:
    """The lines of a Markdown text outside fenced code blocks, with their 1-based numbers."""
    lines: list[tuple[int, str]] = []
    fence: str | None = None
    for number, line in enumerate(text.split('\n'), start=1):
        match = _FENCE.match(line)
        if fence is not None:
            if match and match.group(1)[0] == fence[0] and len(match.group(1)) >= len(fence) \
                    and not line.strip()[len(match.group(1)):].strip():
                fence = None
            continue
        if match:
            fence = match.group(1)
            continue
        lines.append((number, line))
    return lines


def links(text: str) -> list[tuple[int, str]]:
    """Every link target of a Markdown text outside code, with its line number."""
    found: list[tuple[int, str]] = []
    for number, line in prose_lines(text):
        line = _CODE_SPAN.sub('', line)
        found.extend((number, target) for target in _INLINE_LINK.findall(line))
        reference = _REFERENCE.match(line)
        if reference:
            found.append((number, reference.group(1)))
    return found


def slug(heading: str) -> str:
    """GitHub's anchor of a heading's text."""
    text = re.sub(r'!?\[([^\]]*)\]\([^)]*\)', r'\1', heading)  # a link: its text
    text = text.strip().lower()
    text = re.sub(r'[^\w\- ]', '', text)
    return text.replace(' ', '-')


def anchors(text: str) -> set[str]:
    """The anchors of every heading of a Markdown text (headings in code blocks are none)."""
    seen: dict[str, int] = {}
    result: set[str] = set()
    for _, line in prose_lines(text):
        match = _HEADING.match(line)
        if not match:
            continue
        base = slug(match.group(2))
        count = seen.get(base, 0)
        seen[base] = count + 1
        result.add(base if count == 0 else f'{base}-{count}')
    return result


def broken_links(path: Path, root: Path = REPO) -> list[str]:
    """The links of a Markdown file that do not resolve, each as ``file:line: target: why``."""
    text = path.read_text(encoding='utf-8')
    problems: list[str] = []
    for number, target in links(text):
        where = f'{path.relative_to(root)}:{number}: {target}'
        if not target or _SCHEME.match(target) or target.startswith('//'):
            continue
        file_part, _, fragment = target.partition('#')
        destination = (path.parent / file_part).resolve() if file_part else path.resolve()
        try:
            destination.relative_to(root.resolve())
        except ValueError:
            problems.append(f'{where}: outside the repository')
            continue
        if not destination.exists():
            problems.append(f'{where}: no such file')
            continue
        if fragment and destination.suffix == '.md':
            if fragment not in anchors(destination.read_text(encoding='utf-8')):
                problems.append(f'{where}: no heading with the anchor #{fragment}')
    return problems


def doc_files() -> list[Path]:
    """README.md and docs/*.md."""
    return [REPO / 'README.md', *sorted((REPO / 'docs').glob('*.md'))]


# --- the checker ----------------------------------------------------------------------------

def test_slugs_follow_github() -> None:
    assert slug('8. Tuning the vibration poles (`margins.py`, `tune.py`, `flexlink tune`)') == \
        '8-tuning-the-vibration-poles-marginspy-tunepy-flexlink-tune'
    assert slug("The plant's parameters") == 'the-plants-parameters'
    assert slug('A command applied one period late (`control.delay_steps`)') == \
        'a-command-applied-one-period-late-controldelay_steps'
    assert slug('See [the page](other.md)') == 'see-the-page'


def test_repeated_headings_are_numbered_and_code_is_no_heading() -> None:
    text = '# Title\n## Part\n## Part\n```sh\n# a comment\n```\n'
    assert anchors(text) == {'title', 'part', 'part-1'}


def test_links_in_code_are_not_links() -> None:
    text = 'see [a](a.md) and `[b](b.md)`\n```md\n[c](c.md)\n```\n![d](img/d.png "t")\n'
    assert links(text) == [(1, 'a.md'), (5, 'img/d.png')]


def test_a_broken_link_or_anchor_is_found(tmp_path: Path) -> None:
    (tmp_path / 'docs').mkdir()
    (tmp_path / 'docs' / 'other.md').write_text('# Other\n## A part\n')
    page = tmp_path / 'README.md'
    page.write_text('[ok](docs/other.md#a-part) [self](#top) [gone](docs/none.md)\n'
                    '[bad anchor](docs/other.md#no-part) [web](https://example.org/x.md)\n'
                    '[up](../outside.md)\n\n# Top\n')
    assert broken_links(page, tmp_path) == [
        'README.md:1: docs/none.md: no such file',
        'README.md:2: docs/other.md#no-part: no heading with the anchor #no-part',
        'README.md:3: ../outside.md: outside the repository']


# --- the docs -------------------------------------------------------------------------------

@pytest.mark.parametrize('path', doc_files(), ids=lambda p: str(p.relative_to(REPO)))
def test_every_relative_link_resolves(path: Path) -> None:
    assert broken_links(path) == []


def test_the_readme_links_every_docs_page() -> None:
    """No page of docs/ is left where a reader of the README cannot find it."""
    readme = (REPO / 'README.md').read_text(encoding='utf-8')
    linked = {(REPO / target.partition('#')[0]).resolve() for _, target in links(readme)}
    pages = set(doc_files()[1:])
    assert sorted(str(p.relative_to(REPO)) for p in pages if p.resolve() not in linked) == []


#: Repository paths in inline code (``tests/...``, ``bench/...``, ...). Outputs that a run
#: creates (``runs/``, the colcon folders) are not files of the repository.
_CODE_PATH = re.compile(r'`((?:tests|bench|ros_ws/src|scenarios|examples|docs|tools)/'
                        r'[A-Za-z0-9_./-]+?)(?:::[A-Za-z0-9_\[\]-]+)?`')


@pytest.mark.parametrize('path', [*doc_files(), REPO / 'bench' / 'README.md'],
                         ids=lambda p: str(p.relative_to(REPO)))
def test_every_repository_path_in_inline_code_exists(path: Path) -> None:
    """A file a page names in code (``tests/unit/.../test_x.py``) is where the page says."""
    missing = [f'{path.relative_to(REPO)}:{number}: {name}'
               for number, line in prose_lines(path.read_text(encoding='utf-8'))
               for name in _CODE_PATH.findall(line)
               if not (REPO / name.rstrip('/.')).exists() and '*' not in name]
    assert missing == []
