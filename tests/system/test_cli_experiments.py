"""The four experiments and the command-line jobs around them (batch, analyze, overlay)."""

import subprocess

from support.rosgraph import executable


def test_analyze_refuses_a_folder_that_is_not_a_bag(tmp_path):
    result = subprocess.run([executable('flexlink'), 'analyze', str(tmp_path)],
                            capture_output=True, text=True)
    assert result.returncode == 2
    assert 'not a bag' in result.stderr
