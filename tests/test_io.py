"""Run-directory files: atomic writes keep the umask's mode, clean stale temporaries,
checksummed files refuse damaged bytes, checkpoints load by tree path."""

import json
import os
import stat
from typing import NamedTuple

import jax
import numpy as np
import pytest
from flax import serialization

from mjx_dreamer.run import checkpoint, files


@pytest.fixture
def umask():
    def set_mask(mask):
        old = os.umask(mask)
        restore.append(old)

    restore = []
    yield set_mask
    for old in reversed(restore):
        os.umask(old)


@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o002, 0o664)])
def test_atomic_write_keeps_the_umask_mode(tmp_path, umask, mask, mode):
    umask(mask)
    path = tmp_path / "config.json"
    files.atomic_write(str(path), b"{}")
    assert stat.S_IMODE(os.stat(path).st_mode) == mode
    files.write_checked(str(tmp_path / checkpoint.CHECKPOINT), b"payload")
    assert stat.S_IMODE(os.stat(tmp_path / checkpoint.CHECKPOINT).st_mode) == mode


def test_stale_temporaries_are_removed_by_the_next_write(tmp_path):
    # What a writer killed mid-write leaves: the old mkstemp name and the current one.
    stale = [".checkpoint.msgpack.k3j_x9a2", ".checkpoint.msgpack.tmp-0a1b2c3d"]
    keep = [".checkpoint.msgpack.notes", ".config.json.tmp-00ff00ff", "checkpoint.old"]
    for name in stale + keep:
        (tmp_path / name).write_bytes(b"partial")
    path = str(tmp_path / checkpoint.CHECKPOINT)
    assert files.temporaries(path) == sorted(str(tmp_path / n) for n in stale)
    files.write_checked(path, b"new")
    names = set(os.listdir(tmp_path))
    assert not names & set(stale)
    assert set(keep) | {checkpoint.CHECKPOINT} == names
    assert bytes(files.read_checked(path)) == b"new"


def test_write_checked_round_trip_and_flipped_bytes_are_refused(tmp_path):
    path = str(tmp_path / "agent.msgpack")
    data = bytes(range(256)) * 40
    files.write_checked(path, data)
    assert bytes(files.read_checked(path)) == data
    size = os.path.getsize(path)
    for offset in (
        files.HEADER + 5,
        size - 1,
        len(files.MAGIC) + 3,
    ):  # payload, end, digest
        files.write_checked(path, data)
        with open(path, "r+b") as f:  # flip one byte in place: same size
            f.seek(offset)
            b = f.read(1)
            f.seek(offset)
            f.write(bytes([b[0] ^ 0x40]))
        assert os.path.getsize(path) == size
        with pytest.raises(files.CheckpointError, match="corrupt agent file .*sha256"):
            files.read_checked(path, what="agent file")
    with pytest.raises(files.CheckpointError, match="no agent file at"):
        files.read_checked(str(tmp_path / "missing"), what="agent file")


def test_files_without_a_checksum_load_with_a_warning(tmp_path, capsys):
    path = tmp_path / checkpoint.CHECKPOINT
    path.write_bytes(b"\x82old msgpack")  # written before checksums existed
    assert bytes(files.read_checked(str(path))) == b"\x82old msgpack"
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no checksum" in err[0] and "unverified" in err[0]


def test_checkpoint_with_flipped_bytes_is_refused(tmp_path):
    tree = {"w": np.arange(1000, dtype=np.float32), "n": np.int32(3)}
    checkpoint.save_checkpoint(str(tmp_path), tree, {"chunk": 1})
    got, meta = checkpoint.load_checkpoint(str(tmp_path), tree)
    np.testing.assert_array_equal(got["w"], tree["w"])
    assert meta == {"chunk": 1}
    path = tmp_path / checkpoint.CHECKPOINT
    raw = bytearray(path.read_bytes())
    raw[-100] ^= 0x01  # one bit of the weights
    path.write_bytes(bytes(raw))
    with pytest.raises(files.CheckpointError, match="corrupt checkpoint"):
        checkpoint.read_checkpoint(str(tmp_path))


class _AB(NamedTuple):
    a: np.ndarray
    b: np.ndarray


class _BA(NamedTuple):  # the same leaves in the other order
    b: np.ndarray
    a: np.ndarray


def _spec(x):
    return jax.ShapeDtypeStruct(x.shape, x.dtype)


def test_checkpoint_arrays_load_by_path_not_by_position(tmp_path):
    a, b = np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32)
    checkpoint.save_checkpoint(str(tmp_path), _AB(a, b), {"chunk": 1})
    stored = checkpoint.read_checkpoint(str(tmp_path))
    assert stored.format == checkpoint.FORMAT == 2 and set(stored.leaves) == {
        ".a",
        ".b",
    }
    # A tree whose order changed but whose shapes match: each array lands by name.
    got, meta = checkpoint.load_checkpoint(str(tmp_path), _BA(_spec(b), _spec(a)))
    np.testing.assert_array_equal(got.a, a)
    np.testing.assert_array_equal(got.b, b)
    assert meta == {"chunk": 1}
    # A leaf the file lacks is refused by its path.
    with pytest.raises(files.CheckpointError, match=r"it lacks \['c'\]"):
        checkpoint.load_checkpoint(str(tmp_path), {"c": _spec(a)})


def _write_payload(path, payload):
    files.write_checked(str(path), serialization.msgpack_serialize(payload))


def test_format_1_files_convert_and_newer_formats_are_refused(tmp_path):
    a, b = np.zeros((2,), np.float32), np.arange(3, dtype=np.int32)
    v1 = {"meta": json.dumps({"chunk": 3}), "leaves": {"0": a, "1": b}}
    _write_payload(tmp_path / checkpoint.CHECKPOINT, v1)
    got, meta = checkpoint.load_checkpoint(str(tmp_path), _AB(_spec(a), _spec(b)))
    np.testing.assert_array_equal(got.b, b)
    assert meta["chunk"] == 3
    with pytest.raises(
        files.CheckpointError, match="has 2 arrays, the config expects 1"
    ):
        checkpoint.load_checkpoint(str(tmp_path), {"a": _spec(a)})
    v3 = {"format": 3, "meta": "{}", "order": [], "leaves": {}}
    _write_payload(tmp_path / checkpoint.CHECKPOINT, v3)
    with pytest.raises(files.CheckpointError, match="has format 3; this version reads"):
        checkpoint.read_checkpoint(str(tmp_path))
