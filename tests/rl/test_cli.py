"""`jaxaero train` checkpoints and resume (bit for bit), load_policy, `jaxaero eval`; and, in real processes,
Ctrl-C during the first compile and during training, two starts on one directory, finished and empty runs,
seeds, damaged files: one line on stderr and the exit status, never a traceback or an abort."""

import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero.cli import main


def _leaves(run_dir):
    with np.load(run_dir / "ckpt.npz") as z:
        return {k: z[k] for k in z.files if k.startswith("leaf_")}


def test_resume_equals_uninterrupted_bit_for_bit(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    common = [
        "train",
        "--preset",
        "tiny",
        "--reward",
        "rc",
        "--seed",
        "3",
        "--iterations",
        "4",
        "--checkpoint-every",
        "2",
        "--no-progress",
    ]
    assert main(common + ["--out", str(a)]) == 0
    assert main(common + ["--out", str(b), "--stop-after", "2"]) == 0
    with np.load(b / "ckpt.npz") as z:
        assert json.loads(bytes(z["meta"]).decode())["iteration"] == 2
    assert main(["train", "--resume", str(b), "--no-progress"]) == 0
    la, lb = _leaves(a), _leaves(b)
    assert la.keys() == lb.keys() and len(la) > 10
    for k in la:
        assert la[k].dtype == lb[k].dtype and np.array_equal(la[k], lb[k]), k
    with np.load(a / "ckpt.npz") as za, np.load(b / "ckpt.npz") as zb:
        np.testing.assert_array_equal(za["metric_v_avg"], zb["metric_v_avg"])
        assert za["metric_v_avg"].shape == (4,)
    # load_policy: jittable, deterministic, physical units
    from jaxaero.rl import load_policy

    pol = load_policy(a)
    s = jnp.zeros(12).at[0:2].set(1.0)
    u = jax.jit(pol)(s)
    assert u.shape == (4,) and 0.0 <= float(u[0]) <= 2 * 0.5 * 9.81 + 1e-5
    assert np.all(np.abs(np.asarray(u[1:])) <= 0.05 + 1e-7)
    np.testing.assert_array_equal(u, pol(s))

    # eval writes its summary and figures
    assert main(["eval", str(a), "--hover-n", "4"]) == 0
    summ = json.loads((a / "eval.json").read_text())
    assert 0.0 <= summ["hover_policy"]["success_rate"] <= 1.0
    assert summ["figure8_rmse_pd_m"] > 0
    for f in ("hover.png", "figure8.png", "training.png"):
        assert (a / f).stat().st_size > 1000
    assert not [p.name for p in a.iterdir() if p.name.endswith(".tmp")]  # written atomically, nothing left over


def test_train_cli_presets_and_hover_check_log(tmp_path):
    import argparse

    from jaxaero.rl import cli, ppo

    sub = argparse.ArgumentParser().add_subparsers()
    cli.register(sub)
    choices = next(a.choices for a in sub.choices["train"]._actions if a.dest == "preset")
    assert tuple(choices) == ppo.PRESETS  # a new preset appears in the CLI by itself
    # the removed performance-experiment flags are gone
    opts = {o for a in sub.choices["train"]._actions for o in a.option_strings}
    assert not opts & {
        "--program",
        "--compile-options",
        "--hover-checks",
        "--async-host",
        "--optimizer",
        "--hover-device",
    }
    # the hover check is timed and logged per checkpoint
    out = tmp_path / "h"
    assert (
        main(
            [
                "train",
                "--preset",
                "tiny",
                "--iterations",
                "2",
                "--checkpoint-every",
                "1",
                "--hover-check",
                "--no-progress",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    log = json.loads((out / "train_log.json").read_text())
    assert [c["iteration"] for c in log["hover_checks"]] == [1, 2]
    assert all(0.0 <= c["success_rate"] <= 1.0 and c["check_s"] > 0 for c in log["hover_checks"])
    for k in (
        "lower_first_chunk_s",
        "compile_first_chunk_s",
        "compile_hover_check_s",
        "init_s",
        "first_chunk_done_s",
        "hover_checks_s",
    ):
        assert log["timing"][k] >= 0.0, k
    assert log["agent_steps"] == 2 * 4 * 8 and log["status"] == "finished"


def test_cli_bad_input_is_one_line_naming_the_field(tmp_path, capsys):
    """Bad arguments stop before any work with the field and its allowed range (argparse: exit 2);
    the library's own checks (ValueError, FileNotFoundError) come out as one line, exit status 2."""
    import pytest

    for argv, field, rng in (
        (["--checkpoint-every", "0"], "--checkpoint-every", ">= 1"),
        (["--iterations", "-3"], "--iterations", ">= 1"),
        (["--stop-after", "x"], "--stop-after", ">= 0"),
        (["--hover-threshold", "1.5"], "--hover-threshold", "(0.0, 1.0]"),
        (["--hover-threshold", "nan"], "--hover-threshold", "(0.0, 1.0]"),
        (["--seed", str(2**64)], "--seed", f"[0, {2**64 - 1}]"),
        (["--seed", "10" * 40], "--seed", f"[0, {2**64 - 1}]"),
        (["--seed", "-1"], "--seed", f"[0, {2**64 - 1}]"),
    ):
        with pytest.raises(SystemExit) as e:
            main(["train", "--preset", "tiny", "--out", str(tmp_path / "r"), *argv])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert field in err and rng in err, err
    assert not (tmp_path / "r").exists()  # nothing was started
    assert main(["eval", str(tmp_path / "none")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("jaxaero eval: error:") and "not a jaxaero run directory" in err and "\n" not in err
    # the module scripts share it: `jaxaero reproduce ch6 --chunk 0` stops in argparse, and a
    # library check raised inside a script's main is one line, status 2
    import pytest as _pytest

    from jaxaero.cli import run_reporting
    from jaxaero.thesis import ch6_study

    with _pytest.raises(SystemExit) as e:
        ch6_study.main(["--out", str(tmp_path / "s"), "--chunk", "0"])
    assert e.value.code == 2 and "--chunk: must be an integer >= 1, got 0" in capsys.readouterr().err

    def bad():
        raise ValueError("n = 0 is invalid: n must be >= 1")

    assert run_reporting("python -m jaxaero.thesis.sls_studies", bad) == 2
    assert capsys.readouterr().err == "python -m jaxaero.thesis.sls_studies: error: n = 0 is invalid: n must be >= 1\n"


def test_policy_shape_and_checkpoint_layout_are_checked(tmp_path):
    """load_policy's policy names the state layout on a wrong shape (batches of (12,) work); a checkpoint
    whose array count differs from this version's runner state is refused with a message, not a KeyError."""
    import pytest

    from jaxaero.rl import load_policy

    out = tmp_path / "p"
    assert main(["train", "--preset", "tiny", "--iterations", "1", "--no-progress", "--out", str(out)]) == 0
    pol = load_policy(out)
    assert pol(jnp.zeros(12)).shape == (4,) and pol(jnp.zeros((3, 12))).shape == (3, 4)
    with pytest.raises(ValueError, match=r"s has shape \(11,\); expected \(12,\)"):
        pol(jnp.zeros(11))
    with np.load(out / "ckpt.npz") as z:
        d = {k: z[k] for k in z.files}
    d.pop(max(k for k in d if k.startswith("leaf_")))
    np.savez(out / "ckpt.npz", **d)
    with pytest.raises(ValueError, match="another version of jaxaero"):
        load_policy(out)
    assert main(["eval", str(out)]) == 2  # the same as one line naming the checkpoint


# ----------------------------------------------------------------------------------------------
# real processes: `python -m jaxaero ...` from this tree, on the CPU, sharing one compilation cache so that
# only the first compiles the tiny preset's programs

ROOT = pathlib.Path(__file__).resolve().parents[2]
TINY4 = ["--preset", "tiny", "--reward", "rc", "--iterations", "4", "--checkpoint-every", "2", "--no-progress"]


@pytest.fixture(scope="module")
def cache_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("xla_cache")


def _env(cache_dir=None):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    if cache_dir is not None:
        env["JAX_COMPILATION_CACHE_DIR"] = str(cache_dir)
    return env


def _popen(args, cache_dir=None):
    return subprocess.Popen(
        [sys.executable, "-m", "jaxaero", *args],
        cwd=ROOT,
        env=_env(cache_dir),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _run(args, cache_dir=None):
    p = _popen(args, cache_dir)
    out, err = p.communicate(timeout=600)
    return p.returncode, out, err


def _clean(rc, err, want_rc):
    """Exit status ``want_rc``, no traceback, no abort (``terminate called ...``: status 134)."""
    assert rc == want_rc, (rc, err[-3000:])
    for bad in ("Traceback", "terminate called", "FATAL", "Aborted", "Exception ignored"):
        assert bad not in err, err[-3000:]


def _one_line(err, start):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(start), err[-3000:]
    return lines[0]


def _log_timing(d):
    try:
        return json.loads((d / "train_log.json").read_text())["timing"]
    except (FileNotFoundError, KeyError):
        return {}


def _wait_for(path, proc, timeout=300):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() - t0 < timeout, f"{path} did not appear"
        time.sleep(0.02)


@pytest.fixture(scope="module")
def ref_run(tmp_path_factory, cache_dir):
    """An uninterrupted tiny run (seed 0, 4 iterations in chunks of 2) in its own process."""
    d = tmp_path_factory.mktemp("proc") / "ref"
    rc, out, err = _run(["train", *TINY4, "--seed", "0", "--out", str(d)], cache_dir)
    _clean(rc, err, 0)
    assert json.loads(out)["status"] == "finished"
    return d


def test_finished_resume_and_stop_after_zero_exit_cleanly(tmp_path, ref_run, cache_dir):
    before = {p.name: p.read_bytes() for p in ref_run.iterdir() if p.name != ".lock"}
    rc, out, err = _run(["train", "--resume", str(ref_run), "--no-progress"], cache_dir)
    _clean(rc, err, 0)
    assert json.loads(out)["status"] == "finished"
    assert {p.name: p.read_bytes() for p in ref_run.iterdir() if p.name != ".lock"} == before  # nothing written
    d = tmp_path / "zero"
    rc, out, err = _run(["train", *TINY4, "--out", str(d), "--stop-after", "0"], cache_dir)
    _clean(rc, err, 0)
    assert sorted(p.name for p in d.iterdir()) == [".lock", "config.json"]


def test_seeds_are_used_in_full_or_refused_before_anything_is_written(tmp_path, ref_run, cache_dir):
    d = tmp_path / "s32"
    rc, _, err = _run(["train", *TINY4, "--seed", str(2**32), "--out", str(d)], cache_dir)
    _clean(rc, err, 0)
    from jaxaero.rl import checkpoint as ck

    (_, r0, _, _), (_, r1, _, _) = ck.load(ref_run), ck.load(d)  # seed 2**32 wrapped to 0 before
    assert not np.array_equal(r0.params["actor"][0]["W"], r1.params["actor"][0]["W"])
    assert not np.array_equal(r0.key, r1.key) and not np.array_equal(r0.env_state.obs, r1.env_state.obs)
    assert json.loads((d / "config.json").read_text())["seed"] == 2**32
    for seed in ("-1", str(2**64)):
        bad = tmp_path / f"bad{seed}"
        rc, _, err = _run(["train", *TINY4, "--seed", seed, "--out", str(bad)], cache_dir)
        assert rc == 2 and f"--seed: must be an integer in [0, {2**64 - 1}]" in err and "Traceback" not in err
        assert not bad.exists()


def test_ctrl_c_during_the_first_compile_then_resume_gives_the_same_run(tmp_path, ref_run, cache_dir):
    d = tmp_path / "c"
    p = _popen(["train", *TINY4, "--seed", "0", "--out", str(d)])  # no cache: a real first compile
    t0 = time.monotonic()
    while "lower_first_chunk_s" not in _log_timing(d):  # the chunk is traced: its compile has begun
        assert p.poll() is None and time.monotonic() - t0 < 300, p.communicate()
        time.sleep(0.01)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=600)
    _clean(p.returncode, err, 130)
    line = _one_line(err, "jaxaero train: interrupted: ")
    assert "holds iteration 0 of 4" in line and f"--resume {d}" in line
    log = json.loads((d / "train_log.json").read_text())
    # sent while the chunk compiled in a background thread (the main thread compiling init or waiting for it): the
    # compilation was waited for, no chunk ran
    assert log["status"] == "interrupted" and "first_chunk_done_s" not in log["timing"]
    assert not (d / "ckpt.npz").exists()
    rc, out, err = _run(["train", "--resume", str(d), "--no-progress"], cache_dir)
    _clean(rc, err, 0)
    la, lb = _leaves(ref_run), _leaves(d)
    assert la.keys() == lb.keys() and all(np.array_equal(la[k], lb[k]) for k in la)
    assert [s["status"] for s in json.loads(out)["segments"]] == ["interrupted", "finished"]


def test_a_concurrent_start_fails_at_once_and_ctrl_c_during_training_saves(tmp_path, cache_dir):
    d = tmp_path / "long"
    args = [
        "train",
        "--preset",
        "tiny",
        "--iterations",
        "100000",
        "--checkpoint-every",
        "2",
        "--no-progress",
        "--out",
        str(d),
    ]
    a = _popen(args, cache_dir)
    b = _popen(args, cache_dir)
    t0 = time.monotonic()
    while a.poll() is None and b.poll() is None:
        assert time.monotonic() - t0 < 300
        time.sleep(0.05)
    loser, winner = (a, b) if a.poll() is not None else (b, a)
    _, err = loser.communicate()
    _clean(loser.returncode, err, 1)
    assert "in use by another jaxaero process" in _one_line(err, "jaxaero train: error: ")
    _wait_for(d / "ckpt.npz", winner)
    time.sleep(0.5)  # a few chunks into training
    winner.send_signal(signal.SIGINT)
    out, err = winner.communicate(timeout=600)
    _clean(winner.returncode, err, 130)
    _one_line(err, "jaxaero train: interrupted: ")
    from jaxaero.rl import checkpoint as ck

    _, rs, hist, _ = ck.load(d)
    log = json.loads((d / "train_log.json").read_text())
    assert log["status"] == "interrupted" and log["iterations"] == int(rs.iteration) >= 2
    assert len(hist["v_avg"]) == int(rs.iteration)
    assert not [q.name for q in d.iterdir() if q.name.endswith(".tmp")]


def test_damaged_files_are_one_line_errors(tmp_path, ref_run, cache_dir, capsys):
    d = tmp_path / "dmg"
    shutil.copytree(ref_run, d)
    raw = (d / "ckpt.npz").read_bytes()
    (d / "ckpt.npz").write_bytes(raw[: len(raw) // 3])
    rc, _, err = _run(["eval", str(d), "--no-figures"], cache_dir)
    _clean(rc, err, 2)
    line = _one_line(err, "jaxaero eval: error: ")
    assert f"{d / 'ckpt.npz'}: checkpoint is truncated or corrupt" in line and "delete it" in line
    # the same in this process for resume, and for the other damaged files
    assert main(["train", "--resume", str(d), "--no-progress"]) == 2
    assert "ckpt.npz: checkpoint is truncated" in _one_line(capsys.readouterr().err, "jaxaero train: error: ")
    (d / "ckpt.npz").write_bytes(b"")
    assert main(["eval", str(d)]) == 2
    assert "ckpt.npz: checkpoint is truncated or corrupt" in capsys.readouterr().err
    (d / "ckpt.npz").write_bytes(raw)
    info = (d / "config.json").read_text()
    (d / "config.json").write_text(info[: len(info) // 2])
    assert main(["train", "--resume", str(d), "--no-progress"]) == 2
    assert "config.json: run configuration is truncated" in _one_line(capsys.readouterr().err, "jaxaero train: error:")
    cfg = json.loads(info)
    cfg["config"]["no_such_knob"] = 1
    (d / "config.json").write_text(json.dumps(cfg))
    assert main(["eval", str(d)]) == 2
    assert "config.json: unknown PPOConfig key(s) 'no_such_knob'" in capsys.readouterr().err
