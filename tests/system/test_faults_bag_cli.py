"""``flexlink bag info|repair``: exit codes and the remains of a writer that never closed."""

import subprocess

from rclpy.serialization import serialize_message

from flexlink_msgs_py import contract
from flexlink_msgs_py.bag import io as bag

from support.rosgraph import executable

STEP_NS = 1_000_000


def flexlink(*args):
    return subprocess.run([executable('flexlink'), *args], capture_output=True, text=True,
                          timeout=120)


def crashed_bag(path, steps):
    """A bag whose writer stopped without closing (what SIGKILL leaves)."""
    writer = bag.open_writer(path, 'mcap', {'note': 'crash'}, split_period_ns=100 * STEP_NS)
    for k in range(steps):
        data = serialize_message(contract.build_tip_state(k * STEP_NS, 0.001 * k, 0.0))
        writer.write(contract.TIP_STATE.name, k * STEP_NS, data)
    return writer  # never closed


def test_repair_then_info(tmp_path):
    path = tmp_path / 'bag'
    crashed_bag(path, 250)
    result = flexlink('bag', 'repair', str(path))
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'messages readable' in result.stdout
    info = flexlink('bag', 'info', str(path))
    assert info.returncode == 0, info.stderr
    assert 'tip_state' in info.stdout
    stamps = [contract.stamp_to_ns(m.header.stamp)
              for _, m in bag.read_bag(path)[contract.TIP_STATE.name]]
    # complete chunks kept; at most the open chunk (100 steps) lost
    assert stamps == [k * STEP_NS for k in range(len(stamps))] and len(stamps) >= 200


def test_exit_codes_for_bad_input(tmp_path):
    assert flexlink('bag', 'info', str(tmp_path / 'missing')).returncode == 2
    empty = tmp_path / 'empty'
    empty.mkdir()
    result = flexlink('bag', 'repair', str(empty))
    assert result.returncode == 2 and 'not a bag' in result.stderr
    assert not list(empty.iterdir())
    assert flexlink('bag', 'info', str(empty)).returncode == 2


def test_a_damaged_metadata_file_is_a_damaged_bag(tmp_path, capsys):
    # info exited 2 (bad input) for an unreadable metadata.yaml but 1 for a damaged data file;
    # both are a damaged bag (exit 1, README), a folder without a bag stays bad input.
    from flexlink_impedance_controller.cli.main import main
    path = tmp_path / 'bag'
    crashed_bag(path, 250)
    assert main(['bag', 'repair', str(path)]) == 0
    capsys.readouterr()
    (path / 'metadata.yaml').write_text('rosbag2_bagfile_information: [unclosed\n')
    assert main(['bag', 'info', str(path)]) == 1
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and 'metadata.yaml unreadable' in err, err
    (path / 'metadata.yaml').unlink()
    assert main(['bag', 'info', str(path)]) == 1
    assert 'metadata.yaml missing' in capsys.readouterr().err
    assert main(['bag', 'info', str(tmp_path / 'missing')]) == 2
