"""flexlink_msgs_py.bag.repair: salvage of damaged MCAP chunks, checks, embedded metadata."""

import pytest

pytest.importorskip('rclpy')

from rclpy.serialization import serialize_message  # noqa: E402

from flexlink_msgs_py import contract  # noqa: E402
from flexlink_msgs_py.bag import io as bag  # noqa: E402
from flexlink_msgs_py.bag import repair as bag_repair  # noqa: E402

CUSTOM = {'scenario_file': 'scenarios/contact.yaml', 'scenario_yaml': 'wall: {x: 0.3}\n'}


def _clock(k):
    return (contract.CLOCK.name, 1_000 + k, serialize_message(contract.build_clock(k * 1000)))


def _bag_with_chunks(path, blocks, per_block):
    """One MCAP file whose records are in ``blocks`` chunks of ``per_block`` clock messages."""
    writer = bag.open_writer(path, 'mcap', CUSTOM, split_period_ns=0)
    messages = []
    for block in range(blocks):
        for k in range(per_block):
            message = _clock(block * per_block + k)
            writer.write(*message)
            messages.append(message)
        writer.flush()  # MCAP: closes the chunk being built
    writer.close()
    (name,) = bag.bag_info(path)['files']
    return path / name, messages


def test_a_chunk_with_a_wrong_crc_gives_no_message_and_the_others_are_salvaged(tmp_path):
    file, messages = _bag_with_chunks(tmp_path / 'run', 3, 5)
    assert bag_repair.check_bag(tmp_path / 'run') == []
    content = bytearray(file.read_bytes())
    victim = messages[7][2]  # in the second chunk
    offset = bytes(content).index(victim)
    content[offset + len(victim) - 1] ^= 0x5A
    file.write_bytes(bytes(content))
    salvaged = bag_repair._salvage_mcap(file)
    # the CRC catches the flipped byte: none of the second chunk's messages comes back
    # altered or at all, the chunks before and after come back unchanged
    stored = bag.fully_qualified(contract.CLOCK.name)
    assert salvaged == [(stored, t_ns, data) for _, t_ns, data in messages[:5] + messages[10:]]
    problems = bag_repair.check_bag(tmp_path / 'run')
    assert len(problems) == 1 and 'damaged' in problems[0]


def test_a_truncated_file_gives_every_message_before_the_cut(tmp_path):
    file, messages = _bag_with_chunks(tmp_path / 'run', 3, 4)
    content = file.read_bytes()
    cut = content.index(messages[9][2])  # inside the third chunk
    file.write_bytes(content[:cut])
    stored = bag.fully_qualified(contract.CLOCK.name)
    assert bag_repair._salvage_mcap(file) == [(stored, t_ns, data)
                                              for _, t_ns, data in messages[:8]]
    assert bag_repair._salvage_mcap(tmp_path / 'run' / 'metadata.yaml') == []


def test_a_file_cut_anywhere_gives_a_prefix_of_its_messages(tmp_path):
    # A full disk can cut a record anywhere, inside a fixed-size field of a message index
    # too: the salvage never raises and returns the messages of the complete chunks before
    # the cut, in order.
    file, messages = _bag_with_chunks(tmp_path / 'run', 3, 2)
    content = file.read_bytes()
    stored = bag.fully_qualified(contract.CLOCK.name)
    expected = [(stored, t_ns, data) for _, t_ns, data in messages]
    cut_file = tmp_path / 'cut.mcap'
    for cut in list(range(8, len(content), 11)) + [len(content)]:  # 11: inside every field
        cut_file.write_bytes(content[:cut])
        salvaged = bag_repair._salvage_mcap(cut_file)
        assert salvaged == expected[:len(salvaged)], cut
    assert salvaged == expected


def test_custom_data_is_read_back_from_the_metadata_embedded_in_a_chunk(tmp_path):
    file, _ = _bag_with_chunks(tmp_path / 'run', 1, 2)
    assert bag_repair._embedded_custom_data(file, 'mcap') == CUSTOM
    (tmp_path / 'run' / 'metadata.yaml').unlink()
    report = bag_repair.repair_bag(tmp_path / 'run')
    assert report['complete'] == [file.name] and report['message_count'] == 2
    assert bag.bag_custom_data(tmp_path / 'run') == CUSTOM
