# SPDX-License-Identifier: Apache-2.0
"""An output path that is a symlink: written through, the link kept (issue 22 §6), by every writer."""

import numpy as np

from cnn_fct_tracker.core.data.mot import atomic_write_text, write_results
from cnn_fct_tracker.core.detections import TrackOutputs
from cnn_fct_tracker.core.model_files import load_npz, save_npz
from cnn_fct_tracker.core.output_paths import write_destination


def test_a_text_output_that_is_a_symlink_is_written_through_and_stays_a_link(tmp_path):
    (tmp_path / "real").mkdir()
    target = tmp_path / "real" / "result.txt"
    target.write_text("old\n")
    target.chmod(0o640)
    link = tmp_path / "result.txt"
    link.symlink_to(target)
    rows = [(1, TrackOutputs(np.array([7]), np.array([[1.0, 2, 3, 4]]), np.array([0.5]), np.array([0])))]
    write_results(link, rows)
    assert link.is_symlink() and link.resolve() == target
    assert target.read_text() == "1,7,1.00,2.00,3.00,4.00,0.5000,-1,-1,-1\n"
    assert target.stat().st_mode & 0o777 == 0o640  # the target keeps its mode
    assert sorted(p.name for p in (tmp_path / "real").iterdir()) == ["result.txt"]  # no temporary left


def test_a_dangling_link_gets_its_target_created_and_a_chain_is_followed(tmp_path):
    target = tmp_path / "made.txt"
    first, second = tmp_path / "a", tmp_path / "b"
    second.symlink_to(target)
    first.symlink_to(second)
    atomic_write_text(first, "x\n")
    assert first.is_symlink() and second.is_symlink() and target.read_text() == "x\n"
    assert write_destination(tmp_path / "plain.txt") == tmp_path / "plain.txt"


def test_a_model_output_that_is_a_symlink_is_written_through(tmp_path):
    target = tmp_path / "model.npz"
    np.savez(target, old=np.zeros(1))
    link = tmp_path / "link.npz"
    link.symlink_to(target)
    save_npz(link, {"weights": np.arange(3.0)})
    assert link.is_symlink() and list(load_npz(target)) == ["weights"]


def test_a_fifo_output_is_refused_by_every_writer_and_left_as_it_was(tmp_path):
    import os
    import stat

    import pytest

    from cnn_fct_tracker.core.data.mot import check_output

    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "to_pipe.txt"
    link.symlink_to(fifo)
    for path in (fifo, link):
        for write in (lambda p: check_output(p), lambda p: atomic_write_text(p, "x\n"),
                      lambda p: save_npz(p, {"weights": np.zeros(1)})):
            with pytest.raises(ValueError, match="is not a regular file") as error:
                write(path)
            assert str(path) in str(error.value)
    # a rename onto it would have made it a regular file: it is still the FIFO, nothing beside it
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe", "to_pipe.txt"]
