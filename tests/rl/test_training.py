"""jaxaero.rl.training.train: seeds, interrupts at every stage (resumable, bit for bit), the appended log,
the progress callback, damaged and foreign files."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import io
from jaxaero.rl import checkpoint as ck
from jaxaero.rl import ppo, training

TINY = ppo.preset("tiny", "rc")  # 4 iterations


def _leaves(run_dir):
    with np.load(run_dir / ck.CKPT) as z:
        return {k: z[k] for k in z.files if k.startswith("leaf_") or k.startswith("metric_")}


def _same_run(a, b):
    la, lb = _leaves(a), _leaves(b)
    assert la.keys() == lb.keys() and len(la) > 10
    for k in la:
        assert la[k].dtype == lb[k].dtype and np.array_equal(la[k], lb[k]), k


@pytest.fixture(scope="module")
def ref(tmp_path_factory):
    """An uninterrupted tiny run: 4 iterations in chunks of 2."""
    d = tmp_path_factory.mktemp("ref") / "run"
    log = training.train(d, TINY, seed=3, checkpoint_every=2)
    assert log["status"] == "finished" and log["iterations"] == 4
    return d


def test_seed_uses_all_64_bits_and_keeps_the_32_bit_keys():
    # below 2**32 the key is jax.random.PRNGKey's (earlier runs keep their bits; 64-bit mode is on here, where
    # PRNGKey itself takes 64-bit seeds in full), and every 64-bit seed has its own key
    for s in (0, 3, 2**31, 2**32 - 1, 2**32, 2**32 + 5, 2**63 + 7, 2**64 - 1):
        np.testing.assert_array_equal(
            training.seed_key(s), jax.random.PRNGKey(s) if s < 2**63 else np.array([s >> 32, s & 0xFFFFFFFF], np.uint32)
        )
    keys = {tuple(np.asarray(training.seed_key(s)).tolist()) for s in (0, 1, 2**32, 2**32 + 1, 2**63, 2**64 - 1)}
    assert len(keys) == 6
    # the initial runner states of seeds 0 and 2**32 differ (they coincided when seeds wrapped to 32 bits)
    init = jax.jit(ppo.make_train(TINY).init)
    p0, p1 = init(training.seed_key(0)).params, init(training.seed_key(2**32)).params
    assert not np.array_equal(p0["actor"][0]["W"], p1["actor"][0]["W"])
    for bad in (-1, 2**64, 2**70, 1.5, "3", True, None):
        with pytest.raises(ValueError, match=r"seed = .* is invalid: must be an integer in \[0, 2\*\*64 - 1\]"):
            training.seed_key(bad)


def test_bad_arguments_fail_before_anything_is_written(tmp_path):
    d = tmp_path / "r"
    for kw, field in (
        ({"seed": -1}, "seed"),
        ({"seed": 2**64}, "seed"),
        ({"checkpoint_every": 0}, "checkpoint_every"),
        ({"stop_after": -1}, "stop_after"),
        ({"num_iterations": 0}, "num_iterations"),
        ({"hover_threshold": 0.0}, "hover_threshold"),
    ):
        with pytest.raises(ValueError, match=f"{field} = .* is invalid"):
            training.train(d, TINY, **kw)
    with pytest.raises(ValueError, match="either config"):
        training.train(d, TINY, resume=d)
    assert not d.exists()


class _Stop(Exception):
    pass


def _interrupt_at(iteration, exc=KeyboardInterrupt):
    """A progress_fn that raises ``exc`` (Ctrl-C) at its first call at ``iteration``."""
    calls = []

    def progress(it, metrics):
        calls.append((it, dict(metrics)))
        if it == iteration:
            raise exc()

    progress.calls = calls
    return progress


def test_interrupted_before_the_first_compile_resumes_to_the_same_bits(tmp_path, ref):
    d = tmp_path / "r"
    prog = _interrupt_at(0)  # the call before the first compilation
    with pytest.raises(training.TrainingInterrupted, match=r"holds iteration 0 of 4 .*--resume"):
        training.train(d, TINY, seed=3, checkpoint_every=2, progress_fn=prog)
    assert not (d / ck.CKPT).exists()
    log = json.loads((d / ck.LOG).read_text())
    assert log["status"] == "interrupted" and [s["status"] for s in log["segments"]] == ["interrupted"]
    prog = _interrupt_at(-1)
    log = training.train(d, resume=d, progress_fn=prog)
    assert log["status"] == "finished" and [s["status"] for s in log["segments"]] == ["interrupted", "finished"]
    _same_run(ref, d)
    # the progress callback: the total first, then every chunk with its metrics
    assert prog.calls[0] == (0, {"num_iterations": 4})
    assert [c[0] for c in prog.calls[1:]] == [2, 4]
    assert all(set(m) >= {"num_iterations", "v_avg", "env_steps_per_s", "chunk_iterations"} for _, m in prog.calls[1:])


def test_interrupted_during_training_saves_and_resumes_to_the_same_bits(tmp_path, ref):
    d = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt, match="holds iteration 2 of 4"):
        training.train(d, TINY, seed=3, checkpoint_every=2, progress_fn=_interrupt_at(2))
    rs_it = ck.load(d)[1].iteration
    log = json.loads((d / ck.LOG).read_text())
    assert int(rs_it) == 2 and log["iterations"] == 2 and log["status"] == "interrupted"
    # any other failure is recorded too, then raised as it is
    with pytest.raises(_Stop):
        training.train(d, resume=d, progress_fn=_interrupt_at(2, _Stop))
    assert json.loads((d / ck.LOG).read_text())["segments"][-1]["status"] == "failed"
    log = training.train(d, resume=d)
    assert [s["status"] for s in log["segments"]] == ["interrupted", "failed", "finished"]
    assert [s["start_iteration"] for s in log["segments"]] == [0, 2, 2]
    _same_run(ref, d)
    # a finished run: nothing is compiled or written
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    assert training.train(d, resume=d)["status"] == "finished"
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before


def _fake_check(tight: bool):
    """A stand-in for evaluate.make_hover_check: passes the hover test at once, and the tight hover always
    (``tight``) or never. A function of the parameters, so it is lowered and compiled like the real check."""

    def make(env_config, s0s=None):
        def check(p):
            on = jnp.sum(jnp.abs(p["actor"][0]["W"])) > 0
            z = jnp.zeros(())
            zi = jnp.zeros((), jnp.int32)
            return {
                "success_rate": jnp.where(on, 1.0, 0.0),
                "median_pos_err": z + 0.01,
                "max_pos_err": z + 0.1,
                "max_speed": z,
                "max_tilt": z,
                "n_outside": zi,
                "n_left": zi,
                "passed": on & tight,
            }

        return jax.jit(check)

    return make


def test_resume_keeps_every_hover_check_and_the_time_to_hover(tmp_path, monkeypatch):
    """The log is appended to: a resumed run keeps the earlier hover checks and the first time to hover
    (the check itself is replaced by a stub that always passes)."""
    from jaxaero.rl import evaluate

    monkeypatch.setattr(evaluate, "make_hover_check", _fake_check(tight=False))
    d = tmp_path / "h"
    log = training.train(d, TINY, seed=1, checkpoint_every=1, num_iterations=3, hover_check=True, stop_on_hover=True)
    assert log["status"] == "hover" and log["hover_iteration"] == 1 and log["iterations"] == 1
    t_hover = log["time_to_hover_s"]
    assert t_hover == log["hover_checks"][0]["wall_s"] > 0
    # resumed with --stop-on-hover again: the run already passed, nothing to do
    assert training.train(d, resume=d, hover_check=True, stop_on_hover=True)["status"] == "hover"
    # resumed to the end: checks 2 and 3 are added, the first pass and its time are kept
    log = training.train(d, resume=d, hover_check=True)
    assert [c["iteration"] for c in log["hover_checks"]] == [1, 2, 3]
    assert log["time_to_hover_s"] == t_hover and log["hover_iteration"] == 1
    walls = [c["wall_s"] for c in log["hover_checks"]]
    assert walls == sorted(walls) and log["wall_s"] >= walls[-1]  # wall time counts over both segments
    assert len(log["segments"]) == 2 and log["status"] == "finished"
    on_disk = json.loads((d / ck.LOG).read_text())
    assert on_disk["hover_checks"] == log["hover_checks"] and on_disk["run_id"] == log["run_id"]
    assert log["time_to_tight_hover_s"] is None and all(not c["tight"]["passed"] for c in log["hover_checks"])


def test_stop_on_the_tight_hover(tmp_path, monkeypatch):
    """stop_on="tight" stops at the first check that passes the tight hover, not at the hover test's pass; a
    run whose checks never pass it trains to the end with the hover test's time set and the tight one None."""
    from jaxaero.rl import evaluate

    with pytest.raises(ValueError, match="stop_on"):
        training.train(tmp_path / "bad", TINY, hover_check=True, stop_on="loose")

    def run(name, tight):
        monkeypatch.setattr(evaluate, "make_hover_check", _fake_check(tight=tight))
        every_chunk = dict(checkpoint_every=1, num_iterations=3, hover_check=True, stop_on_hover=True)
        return training.train(tmp_path / name, TINY, seed=1, stop_on="tight", **every_chunk)

    log = run("never", tight=False)
    assert log["status"] == "finished" and log["iterations"] == 3 and log["hover_iteration"] == 1
    assert log["time_to_tight_hover_s"] is None and log.get("tight_hover_iteration") is None
    log = run("tight", tight=True)
    assert log["status"] == "hover" and log["iterations"] == 1 and log["tight_hover_iteration"] == 1
    assert log["time_to_tight_hover_s"] == log["hover_checks"][0]["wall_s"] > 0
    assert log["hover_checks"][0]["tight"] == {
        "passed": True,
        "median_pos_err_m": pytest.approx(0.01),
        "max_pos_err_m": pytest.approx(0.1),
        "max_speed_m_s": 0.0,
        "max_tilt_deg": 0.0,
        "n_outside": 0,
        "n_left": 0,
    }


def test_damaged_and_foreign_files_name_the_file(tmp_path, ref, monkeypatch):
    """Truncated, empty, byte-flipped or foreign checkpoints and damaged configs raise DamagedFileError
    naming the file, for resume and for load (eval, load_policy); nothing is trained."""
    import shutil

    def copy():
        d = tmp_path / f"c{len(list(tmp_path.iterdir()))}"
        shutil.copytree(ref, d)
        return d

    raw = (ref / ck.CKPT).read_bytes()
    cases = {"truncated": raw[: len(raw) // 2], "empty": b"", "flipped": None}
    for name, data in cases.items():
        d = copy()
        if data is None:  # one byte in the middle of the largest array's data (the zip CRC catches it)
            import zipfile

            m = max(zipfile.ZipFile(ref / ck.CKPT).infolist(), key=lambda i: i.file_size)
            b = bytearray(raw)
            b[m.header_offset + 30 + len(m.filename) + m.file_size // 2] ^= 0xFF
            data = bytes(b)
        (d / ck.CKPT).write_bytes(data)
        for fn in (lambda d=d: training.train(d, resume=d), lambda d=d: ck.load(d)):
            with pytest.raises(io.DamagedFileError, match="ckpt.npz: checkpoint is truncated or corrupt") as e:
                fn()
            assert e.value.path == d / ck.CKPT and "delete it" in str(e.value), name
    # a checkpoint of another run (another run id) under this config
    d = copy()
    leaves, metrics, meta = ck.read_arrays(ref / ck.CKPT)
    ck.save(d, leaves, metrics, {**meta, "run_id": "0" * 32})
    with pytest.raises(io.DamagedFileError, match="ckpt.npz: belongs to another run: its run_id"):
        training.train(d, resume=d)
    # config.json: truncated, an unknown key, edited after the start (the hash no longer matches)
    info = json.loads((ref / ck.CONFIG).read_text())
    for text, msg in (
        (json.dumps(info)[:100], "run configuration is truncated or not valid JSON"),
        (json.dumps({**info, "config": {**info["config"], "bogus": 1}}), "unknown PPOConfig key"),
        (json.dumps({**info, "seed": 4}), "its config, seed or checkpoint_every were changed"),
        (json.dumps([1, 2]), "not a jaxaero run configuration"),
    ):
        d = copy()
        (d / ck.CONFIG).write_text(text)
        for fn in (lambda d=d: training.train(d, resume=d), lambda d=d: ck.load(d)):
            with pytest.raises(io.DamagedFileError, match=f"config.json: {msg}"):
                fn()
        assert (d / ck.CKPT).read_bytes() == raw  # nothing was trained
    # a log of another run
    d = copy()
    (d / ck.LOG).write_text(json.dumps({"run_id": "x", "hover_checks": []}))
    with pytest.raises(io.DamagedFileError, match="train_log.json: belongs to another run"):
        training.train(d, resume=d, num_iterations=6)
    # keys of retired experiment knobs are read without them (runs written before they went): a run whose config
    # and checkpoint both carry such a key still loads
    d = copy()
    monkeypatch.setitem(ck._RETIRED, ppo.PPOConfig, ck._RETIRED[ppo.PPOConfig] + ("old_knob",))
    cfg = {**info["config"], "old_knob": True}
    h = ck.config_hash(cfg, 3, 2)
    (d / ck.CONFIG).write_text(json.dumps({**info, "config": cfg, "config_hash": h}))
    ck.save(d, leaves, metrics, {**meta, "config_hash": h})
    assert int(ck.load(d)[1].iteration) == 4
