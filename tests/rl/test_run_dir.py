"""Run directories: a new run never overwrites or mixes with another, --force replaces one in one step,
a second writer is kept out, unwritable or file outputs fail before any training, stray temporaries go.
(Set-up only, ``stop_after=0``: nothing here compiles a training chunk.)"""

import json
import os
import subprocess

import pytest

from jaxaero import io
from jaxaero.cli import main
from jaxaero.rl import checkpoint as ck
from jaxaero.rl import ppo, training

TINY = ppo.preset("tiny", "rc")


def _new(d, **kw):
    return training.train(d, TINY, seed=kw.pop("seed", 0), stop_after=0, **kw)


def test_a_new_run_refuses_a_directory_that_holds_one_unless_forced(tmp_path):
    d = tmp_path / "r"
    assert _new(d)["status"] == "stopped"
    info = json.loads((d / ck.CONFIG).read_text())
    (d / "eval.json").write_text("{}")  # a result of the first run
    with pytest.raises(FileExistsError, match=r"already holds a run; continue it with --resume .* --force"):
        _new(d, seed=5)
    assert json.loads((d / ck.CONFIG).read_text()) == info  # untouched
    # --force: the new run replaces the old one entirely (its results go too), in one step
    _new(d, seed=5, force=True)
    new = json.loads((d / ck.CONFIG).read_text())
    assert new["seed"] == 5 and new["run_id"] != info["run_id"] and not (d / "eval.json").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # no temporary directory is left beside it
    # a non-empty directory that holds no run is never replaced, not even with --force
    other = tmp_path / "mine"
    other.mkdir()
    (other / "notes.txt").write_text("keep")
    for force in (False, True):
        with pytest.raises(FileExistsError, match="mine"):
            _new(other, force=force)
    assert (other / "notes.txt").read_text() == "keep" and sorted(os.listdir(other)) == [".lock", "notes.txt"]
    # an empty directory (or one left with only a lock file) is a fine place for a new run
    (tmp_path / "empty").mkdir()
    assert _new(tmp_path / "empty")["status"] == "stopped"


def test_replace_directory_swaps_in_one_step(tmp_path):
    old, new = tmp_path / "old", tmp_path / "new"
    old.mkdir()
    new.mkdir()
    (old / "a").write_text("old")
    (new / "b").write_text("new")
    io.replace_directory(new, old)
    assert os.listdir(old) == ["b"] and not new.exists()
    # without renameat2 (another OS or filesystem): the two-rename fallback gives the same result
    (tmp_path / "n2").mkdir()
    (tmp_path / "n2" / "c").write_text("newer")
    orig = io._rename_exchange
    try:
        io._rename_exchange = lambda a, b: False
        io.replace_directory(tmp_path / "n2", old)
    finally:
        io._rename_exchange = orig
    assert os.listdir(old) == ["c"] and sorted(os.listdir(tmp_path)) == ["old"]


def test_a_second_writer_is_kept_out(tmp_path):
    d = tmp_path / "r"
    _new(d)
    before = (d / ck.CONFIG).read_bytes()
    with io.directory_lock(d):  # another writer holds the directory (flock: per open file)
        for fn in (lambda: _new(d, force=True), lambda: training.train(d, resume=d)):
            with pytest.raises(io.DirectoryInUseError, match="in use by another jaxaero process"):
                fn()
        assert main(["train", "--resume", str(d), "--no-progress"]) == 1
    assert (d / ck.CONFIG).read_bytes() == before


def test_unusable_outputs_fail_before_training(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "sub"):
        with pytest.raises(FileExistsError):
            _new(out)
        assert main(["train", "--preset", "tiny", "--stop-after", "0", "--no-progress", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("jaxaero train: error: ") and str(f) in err and err.count("\n") == 1, err
    # a read-only run directory: resuming fails at once, before a chunk is trained
    d = tmp_path / "ro"
    _new(d)
    undo = _make_read_only(d)
    try:
        with pytest.raises(PermissionError, match=f"cannot write into {d}"):
            training.train(d, resume=d)
        assert main(["train", "--resume", str(d), "--no-progress"]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"jaxaero train: error: cannot write into {d}") and err.count("\n") == 1, err
    finally:
        undo()
    assert not (d / ck.CKPT).exists() and not (d / ck.LOG).exists()


def _make_read_only(d):
    """Make ``d`` unwritable (chmod; as root, which ignores modes, the immutable attribute); returns the undo."""
    os.chmod(d, 0o555)
    try:
        (d / ".probe").write_text("")
    except PermissionError:
        return lambda: os.chmod(d, 0o755)
    (d / ".probe").unlink()
    os.chmod(d, 0o755)
    r = subprocess.run(["chattr", "+i", str(d)], capture_output=True)
    assert r.returncode == 0, f"cannot make {d} read-only here: {r.stderr!r}"
    return lambda: subprocess.run(["chattr", "-i", str(d)], check=True)


def test_stray_temporaries_are_removed_and_resume_copies_a_run(tmp_path):
    d = tmp_path / "r"
    _new(d)
    stray = [d / ".ckpt.npz.abc123.tmp", d / ".train_log.json.x.tmp"]  # what a SIGKILL mid-write leaves
    for p in stray:
        p.write_bytes(b"partial")
    assert training.train(d, resume=d, stop_after=0)["status"] == "stopped"
    assert not any(p.exists() for p in stray)
    # --resume A --out B: B gets a copy of A's run (same identity) and continues there; A is not touched
    b = tmp_path / "b"
    training.train(b, resume=d, stop_after=0)
    assert json.loads((b / ck.CONFIG).read_text()) == json.loads((d / ck.CONFIG).read_text())
    with pytest.raises(FileExistsError, match="already holds a run"):
        training.train(b, resume=d, stop_after=0)
    # the chunk length of a run is fixed; extending it keeps its identity
    with pytest.raises(ValueError, match="its chunks are"):
        training.train(d, resume=d, checkpoint_every=3)
    training.train(d, resume=d, num_iterations=9, stop_after=0)
    info = json.loads((d / ck.CONFIG).read_text())
    assert info["config"]["num_iterations"] == 9 and ck.read_run_info(d)[1]["run_id"] == info["run_id"]
    with pytest.raises(FileNotFoundError, match="not a jaxaero run directory"):
        training.train(tmp_path / "none", resume=tmp_path / "none")


def test_the_authors_config_round_trips_and_refuses_the_hover_check(tmp_path):
    """A run of the authors preset stores its AuthorsEnvConfig and reads it back (so --resume works);
    the hover test, which flies the (6.23) environment, is refused for it before anything is written."""
    import json

    from jaxaero.rl import checkpoint as ck
    from jaxaero.rl import ppo, training

    cfg = ppo.preset("authors", "rb")
    back = ck.config_from_dict(json.loads(json.dumps(ck.config_to_dict(cfg))))
    assert back == cfg and type(back.env) is type(cfg.env)
    with pytest.raises(ValueError, match="hover_check"):
        training.train(tmp_path / "r", cfg, hover_check=True)
    assert not (tmp_path / "r").exists()
