"""Checkpoint integrity: checksums, finiteness, fallback to the newest intact step."""

import json
import shutil

import flax.struct
import numpy as np
import pytest

from armjax import checkpoint


@flax.struct.dataclass
class Small:
    w: np.ndarray
    b: np.ndarray
    n: np.ndarray


def small(k, size=4096):
    # random floats: incompressible, so flipped bytes change values rather than break decompression
    rng = np.random.default_rng(k)
    return Small(w=rng.standard_normal(size).astype(np.float32), b=np.full((3, 5), float(k)),
                 n=np.asarray(k, np.int32))


def saved(tmp_path, steps=(1, 2, 3), **kw):
    mngr = checkpoint.manager(tmp_path / "ck", **kw)
    for k in steps:
        checkpoint.save(mngr, k, small(k), wait=False)
    checkpoint.wait(mngr)
    return tmp_path / "ck"


def largest_data_file(directory, step):
    return max((directory / str(step) / "default" / "ocdbt.process_0" / "d").iterdir(), key=lambda p: p.stat().st_size)


def flip(path, n=3):
    data = bytearray(path.read_bytes())
    for i in range(1, n + 1):
        data[i * len(data) // (n + 1)] ^= 0xFF
    path.write_bytes(bytes(data))


def restore_valid(directory, template=None):
    # a fresh manager, as a resumed run makes
    return checkpoint.restore_valid(checkpoint.manager(directory), small(0) if template is None else template)


def assert_equal(a, b):
    for x, y in zip((a.w, a.b, a.n), (b.w, b.b, b.n)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_intact_run_restores_the_newest_step(tmp_path):
    d = saved(tmp_path)
    state, step, skipped = restore_valid(d)
    assert (step, skipped) == (3, [])
    assert_equal(state, small(3))
    assert_equal(checkpoint.restore(checkpoint.manager(d), small(0), step=2), small(2))


def test_flipped_bytes_fail_the_checksum_and_fall_back(tmp_path, capfd):
    d = saved(tmp_path)
    big = largest_data_file(d, 3)
    size = big.stat().st_size
    flip(big)
    assert big.stat().st_size == size
    capfd.readouterr()
    state, step, skipped = restore_valid(d)
    assert step == 2
    assert_equal(state, small(2))
    assert [s for s, _ in skipped] == [3] and "checksum" in skipped[0][1]
    with pytest.raises(checkpoint.CorruptCheckpoint, match=r"step 3 .*checksum"):
        checkpoint.restore(checkpoint.manager(d), small(0))
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


@pytest.mark.parametrize("damage", ["truncate", "delete_data", "delete_metadata", "delete_item_dir", "empty_all"])
def test_unreadable_newest_step_falls_back_quietly(tmp_path, capfd, damage):
    d = saved(tmp_path)
    big = largest_data_file(d, 3)
    if damage == "truncate":
        big.write_bytes(big.read_bytes()[: big.stat().st_size // 2])
    elif damage == "delete_data":
        big.unlink()
    elif damage == "delete_metadata":
        (d / "3" / "default" / "_METADATA").unlink()
    elif damage == "delete_item_dir":
        # also checks a failed read leaves the manager able to read the others
        shutil.rmtree(d / "3" / "default")
    else:
        for p in big.parent.iterdir():
            p.write_bytes(b"")
    capfd.readouterr()
    state, step, skipped = restore_valid(d)
    out = capfd.readouterr()
    assert step == 2
    assert_equal(state, small(2))
    assert len(skipped) == 1 and skipped[0][0] == 3
    assert "\n" not in skipped[0][1] and len(skipped[0][1]) < 300
    assert out.out == "" and out.err == ""  # no Orbax tracebacks or log lines


def test_non_finite_state_is_skipped(tmp_path):
    mngr = checkpoint.manager(tmp_path / "ck")
    checkpoint.save(mngr, 1, small(1))
    bad = small(2)
    bad.w[7] = np.nan
    checkpoint.save(mngr, 2, bad)
    state, step, skipped = restore_valid(tmp_path / "ck")
    assert step == 1
    assert skipped[0][0] == 2 and "non-finite" in skipped[0][1] and "['w']" in skipped[0][1]
    with pytest.raises(checkpoint.CorruptCheckpoint, match="non-finite"):
        checkpoint.restore(checkpoint.manager(tmp_path / "ck"), small(0))


def test_step_without_checksum_file_is_accepted_if_finite(tmp_path):
    # checkpoints of older runs have no checksum file
    d = saved(tmp_path, steps=(1, 2))
    (d / "2" / checkpoint.CHECKSUM_FILE).unlink()
    _, step, skipped = restore_valid(d)
    assert (step, skipped) == (2, [])
    bad = small(3)
    bad.b[0, 0] = np.inf
    mngr = checkpoint.manager(d)
    checkpoint.save(mngr, 3, bad)
    (d / "3" / checkpoint.CHECKSUM_FILE).unlink()
    _, step, skipped = restore_valid(d)
    assert step == 2 and skipped[0][0] == 3 and "non-finite" in skipped[0][1] and "['b']" in skipped[0][1]


def test_all_steps_damaged_is_one_clear_error(tmp_path):
    d = saved(tmp_path)
    flip(largest_data_file(d, 3))
    largest_data_file(d, 2).unlink()
    (d / "1" / checkpoint.CHECKSUM_FILE).write_text("{not json")
    with pytest.raises(checkpoint.CorruptCheckpoint) as e:
        restore_valid(d)
    assert isinstance(e.value, ValueError)
    msg = str(e.value)
    assert "step 3: checksum" in msg and "step 2: unreadable" in msg and "step 1: checksum file unreadable" in msg


def test_other_shape_is_incompatible_not_skipped(tmp_path):
    d = saved(tmp_path)
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match=r"step 3 .*does not match this config.*\['w'\]"):
        restore_valid(d, small(0, size=128))
    with pytest.raises(checkpoint.IncompatibleCheckpoint):
        checkpoint.restore(checkpoint.manager(d), small(0, size=128))


def test_no_checkpoint_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError):
        restore_valid(tmp_path / "ck")


def test_unfinished_write_is_ignored(tmp_path):
    # what Orbax leaves when killed mid-save: <step>.orbax-checkpoint-tmp-<timestamp>
    d = saved(tmp_path)
    tmp = d / "4.orbax-checkpoint-tmp-1712345678"
    shutil.copytree(d / "3", tmp)
    flip(tmp / "default" / "ocdbt.process_0" / "d" / largest_data_file(d, 3).name)
    (tmp / "junk").write_bytes(b"\x00garbage")
    (d / "5.orbax-checkpoint-tmp-99").mkdir()
    mngr = checkpoint.manager(d)
    assert mngr.latest_step() == 3 and list(mngr.all_steps()) == [1, 2, 3]
    _, step, skipped = checkpoint.restore_valid(mngr, small(0))
    assert (step, skipped) == (3, [])


def test_async_saves_leave_checksums_and_max_to_keep_removes_them(tmp_path):
    d = tmp_path / "ck"
    mngr = checkpoint.manager(d, max_to_keep=2)
    checkpoint.save(mngr, 1, small(1), wait=False)
    checkpoint.save(mngr, 2, small(2), wait=False)
    # the second save waited for the first and wrote its checksum
    assert (d / "1" / checkpoint.CHECKSUM_FILE).exists()
    checkpoint.save(mngr, 3, small(3), wait=False)
    checkpoint.save(mngr, 4, small(4), wait=False)
    checkpoint.wait(mngr)
    assert sorted(mngr.all_steps()) == [3, 4]
    assert sorted(p.name for p in d.iterdir()) == ["3", "4"]
    for k in (3, 4):
        record = json.loads((d / str(k) / checkpoint.CHECKSUM_FILE).read_text())
        assert record["step"] == k
        assert record["sha256"] == checkpoint.digest({"b": small(k).b, "n": small(k).n, "w": small(k).w})
    fresh = checkpoint.manager(d, max_to_keep=2)
    assert fresh.latest_step() == 4 and sorted(fresh.all_steps()) == [3, 4]
    checkpoint.save(fresh, 5, small(5))  # wait=True: checksum on disk at once, step 3 cleaned up
    assert sorted(p.name for p in d.iterdir()) == ["4", "5"]
    assert (d / "5" / checkpoint.CHECKSUM_FILE).exists()
    assert_equal(checkpoint.restore(fresh, small(0)), small(5))


def test_restore_right_after_async_save_sees_its_checksum(tmp_path):
    mngr = checkpoint.manager(tmp_path / "ck")
    checkpoint.save(mngr, 1, small(1), wait=False)
    assert_equal(checkpoint.restore(mngr, small(0)), small(1))
    assert (tmp_path / "ck" / "1" / checkpoint.CHECKSUM_FILE).exists()


def test_structure_unlike_the_recorded_one_is_damage_not_config(tmp_path):
    # arrays that read back unlike those saved (damaged metadata) are skipped;
    # a config change shows in every step and raises at once (test above)
    d = saved(tmp_path, steps=(1, 2))
    path = d / "2" / checkpoint.CHECKSUM_FILE
    record = json.loads(path.read_text())
    path.write_text(json.dumps({**record, "structure_sha256": "0" * 64}))
    with pytest.raises(checkpoint.IncompatibleCheckpoint, match="step 1 "):
        restore_valid(d, small(0, size=128))
    _, step, skipped = restore_valid(d)
    assert (step, skipped) == (2, [])  # the structure digest is only consulted on a mismatch
