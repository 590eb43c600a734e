"""Run-directory files: atomic writes keep the umask's mode, clean stale temporaries,
checksummed files refuse damaged bytes, checkpoints load by tree path."""

import json
import os
import signal
import stat
from typing import NamedTuple

import jax
import numpy as np
import pytest
from flax import serialization

from mjx_dreamer.run import checkpoint, files, lock, rundir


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


def _log(tmp_path, text: bytes):
    path = tmp_path / "metrics.jsonl"
    path.write_bytes(text)
    return files.JsonlWriter(str(path)), path


def test_resume_mends_a_torn_last_line_and_drops_rows_past_the_checkpoint(tmp_path):
    rows = [{"env_steps": s, "x": "y" * 40} for s in (100, 200, 300)]
    whole = b"".join(json.dumps(r, sort_keys=True).encode() + b"\n" for r in rows)
    log, path = _log(tmp_path, whole + whole[:25])  # a line cut short by a crash
    notes = log.resume_to("env_steps", 200)
    assert [r["env_steps"] for r in files.read_jsonl(str(path))] == [100, 200]
    assert len(notes) == 2 and "torn last line (25 bytes)" in notes[0]
    assert "dropped 1 rows past the checkpoint" in notes[1]
    assert log.resume_to("env_steps", 200) == []  # a whole log is left as it is
    # A damaged line before the last was not left by an append: refused, file kept.
    log, path = _log(tmp_path, whole[:30] + b"\n" + whole)
    with pytest.raises(files.CheckpointError, match="line 1 is damaged"):
        log.resume_to("env_steps", 300)
    assert path.read_bytes() == whole[:30] + b"\n" + whole


def test_a_line_is_one_write_and_the_fault_point_cuts_it(tmp_path, monkeypatch):
    log, path = _log(tmp_path, b"")
    log.write({"env_steps": 1})
    kills = []

    class Killed(BaseException):
        pass

    def kill(pid, sig):  # the process ends here: nothing after it runs
        kills.append(sig)
        raise Killed

    monkeypatch.setattr(os, "kill", kill)
    monkeypatch.setenv("MJX_DREAMER_FAULT", "metrics.jsonl:half#2")
    log.write({"env_steps": 2, "loss": 0.5})  # its first pass: written whole
    with pytest.raises(Killed):
        log.write({"env_steps": 3, "loss": 0.25})  # the second: half, then SIGKILL
    text = path.read_bytes()
    assert kills == [signal.SIGKILL] and text.count(b"\n") == 2
    assert not text.endswith(b"\n")
    assert len(log.resume_to("env_steps", 3)) == 1
    assert [r["env_steps"] for r in files.read_jsonl(str(path))] == [1, 2]


def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    d = tmp_path / "run"
    with lock.locked(str(d)):
        assert (d / lock.LOCK).read_text().strip() == str(os.getpid())
        with pytest.raises(lock.Busy, match=rf"in use by process {os.getpid()}"):
            with lock.locked(str(d)):
                pass
        lock.check_free(str(tmp_path))  # no lock file: free
        with pytest.raises(lock.Busy, match="in use by process"):
            lock.check_free(str(d))
        # A resume of a directory in use says so first, before steps or checkpoint.
        with pytest.raises(lock.Busy, match="in use by process"):
            rundir.resolve([f"resume={d}", "steps=1"])
    lock.check_free(str(d))
    with lock.locked(str(d)):  # released when the holder is done
        pass
    new = tmp_path / "new"
    with pytest.raises(RuntimeError):  # a folder made for a run that failed goes
        with lock.locked(str(new)):
            raise RuntimeError("refused")
    assert not new.exists()


def test_output_folders_that_cannot_be_written_are_refused(tmp_path):
    files.check_writable(str(tmp_path / "a" / "b"))  # creatable: nothing made
    assert not (tmp_path / "a").exists() and os.listdir(tmp_path) == []
    (tmp_path / "f").write_text("x")
    with pytest.raises(files.CheckpointError, match="is a file, not a folder"):
        files.check_writable(str(tmp_path / "f"))
    with pytest.raises(files.CheckpointError, match="is a file, not a folder"):
        files.check_writable(str(tmp_path / "f" / "sub"))
    with pytest.raises(files.CheckpointError, match="cannot be written"):
        files.check_writable("/proc/mjx-dreamer-test")


def test_a_damaged_header_is_refused_and_its_digest_printed_as_text(tmp_path):
    path = tmp_path / checkpoint.CHECKPOINT
    files.write_checked(str(path), serialization.msgpack_serialize({"a": 1}))
    blob = path.read_bytes()
    path.write_bytes(b"n" + blob[1:])  # the magic's first byte damaged
    with pytest.raises(files.CheckpointError, match="neither the checksum header"):
        files.verify_checked(str(path))
    bad = blob[: len(files.MAGIC)] + b"\xff\xfe" + blob[len(files.MAGIC) + 2 :]
    path.write_bytes(bad)
    with pytest.raises(files.CheckpointError) as e:
        files.verify_checked(str(path))
    assert "\ufffd" not in str(e.value) and "vs ??" in str(e.value)
