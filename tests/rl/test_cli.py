"""`jaxaero train` checkpoints and resume (bit for bit), load_policy, `jaxaero eval`."""

import json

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
    common = ["train", "--preset", "tiny", "--reward", "rc", "--seed", "3", "--iterations", "4",
              "--checkpoint-every", "2", "--no-progress"]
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
    # --program split (rollout and learn as two programs per iteration), interrupted and resumed: on XLA:CPU the
    # same bits as the fused chunks (same operations; only the program boundaries differ)
    d = tmp_path / "d"
    assert main(common + ["--out", str(d), "--program", "split", "--stop-after", "2"]) == 0
    assert main(["train", "--resume", str(d), "--no-progress", "--program", "split"]) == 0
    ld = _leaves(d)
    for k in la:
        assert np.array_equal(la[k], ld[k]), k
    assert json.loads((d / "train_log.json").read_text())["program"] == "split"
    # --optimizer flat (Adam on one vector per network): stored in the run's config, kept on resume (the flag is not
    # given again), the same parameters to rounding; Adam's state is laid out differently, so other leaves
    from jaxaero.rl import checkpoint as ck

    e = tmp_path / "e"
    assert main(common + ["--out", str(e), "--optimizer", "flat", "--stop-after", "2"]) == 0
    assert json.loads((e / "config.json").read_text())["config"]["flat_optimizer"] is True
    assert main(["train", "--resume", str(e), "--no-progress"]) == 0
    assert json.loads((e / "train_log.json").read_text())["optimizer"] == "flat"
    assert json.loads((a / "train_log.json").read_text())["optimizer"] == "leaves"
    (cfg_a, rs_a, _, _), (cfg_e, rs_e, _, _) = ck.load(a), ck.load(e)
    assert (cfg_a.flat_optimizer, cfg_e.flat_optimizer) == (False, True) and int(rs_e.iteration) == 4
    for x, y in zip(jax.tree_util.tree_leaves(rs_a.params), jax.tree_util.tree_leaves(rs_e.params)):
        np.testing.assert_allclose(x, y, rtol=1e-4, atol=1e-6)
    assert _leaves(e).keys() != la.keys()
    # a different seed gives a different run (the comparison above can fail)
    c = tmp_path / "c"
    assert main(common[:5] + ["--seed", "4"] + common[7:] + ["--out", str(c)]) == 0
    lc = _leaves(c)
    assert not all(np.array_equal(la[k], lc[k]) for k in la)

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


def test_train_cli_presets_and_hover_check_log(tmp_path):
    import argparse

    from jaxaero.rl import cli, ppo

    sub = argparse.ArgumentParser().add_subparsers()
    cli.register(sub)
    choices = next(a.choices for a in sub.choices["train"]._actions if a.dest == "preset")
    assert tuple(choices) == ppo.PRESETS
    g, f = ppo.preset("gpu", "rb"), ppo.preset("fast", "rb")
    assert g.joint_epochs and g.num_envs * g.num_steps >= f.num_envs * f.num_steps and g.env == f.env
    # the check on the host CPU (here the only device) is timed and logged per checkpoint
    out = tmp_path / "h"
    assert main(["train", "--preset", "tiny", "--iterations", "2", "--checkpoint-every", "1", "--hover-check",
                 "--hover-device", "cpu", "--no-progress", "--out", str(out)]) == 0
    log = json.loads((out / "train_log.json").read_text())
    assert log["hover_device"] == "cpu" and [c["iteration"] for c in log["hover_checks"]] == [1, 2]
    for k in ("jax_import_s", "compile_first_chunk_s", "compile_hover_check_s", "init_s", "first_chunk_done_s",
              "hover_checks_s"):
        assert log["timing"][k] >= 0.0, k
    assert log["agent_steps"] == 2 * 4 * 8
    # the same run with checkpoint writes and checks in background threads (what accelerators do by
    # default): the same checkpoint bit for bit and the same checks, in order
    out2 = tmp_path / "h_async"
    assert main(["train", "--preset", "tiny", "--iterations", "2", "--checkpoint-every", "1", "--hover-check",
                 "--hover-device", "cpu", "--no-progress", "--async-host", "on", "--hover-checks", "all",
                 "--out", str(out2)]) == 0
    log2 = json.loads((out2 / "train_log.json").read_text())
    assert log2["async_host"] and not log["async_host"]
    assert log["hover_check_policy"] == "all" == log2["hover_check_policy"]
    assert [(c["iteration"], c["success_rate"]) for c in log2["hover_checks"]] == \
        [(c["iteration"], c["success_rate"]) for c in log["hover_checks"]]
    with np.load(out / "ckpt.npz") as a, np.load(out2 / "ckpt.npz") as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # --hover-checks latest (the default with --async-host): an ordered subset of those checks with the same
    # results, always including the last checkpoint; the checkpoint is unchanged
    out3 = tmp_path / "h_latest"
    assert main(["train", "--preset", "tiny", "--iterations", "2", "--checkpoint-every", "1", "--hover-check",
                 "--hover-device", "cpu", "--no-progress", "--async-host", "on", "--out", str(out3)]) == 0
    log3 = json.loads((out3 / "train_log.json").read_text())
    ref = {c["iteration"]: c["success_rate"] for c in log["hover_checks"]}
    got = [(c["iteration"], c["success_rate"]) for c in log3["hover_checks"]]
    assert log3["hover_check_policy"] == "latest" and got and got[-1][0] == 2
    assert [i for i, _ in got] == sorted(i for i, _ in got) and all(ref[i] == r for i, r in got)
    assert log3["hover_checks_skipped"] == 2 - len(got)
    with np.load(out / "ckpt.npz") as a, np.load(out3 / "ckpt.npz") as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_latest_hover_checks_are_an_ordered_subset_ending_with_the_last_checkpoint(tmp_path):
    """``--hover-checks latest`` (the default with --async-host): a check that is slower than a chunk makes the
    checker skip to the newest checkpoint. What it checks is a subset of what ``all`` checks, in order, with
    the same results, always including the last checkpoint (the CLI run: in
    ``test_train_cli_presets_and_hover_check_log``)."""
    import time

    from jaxaero.rl import cli

    # a slow check (0.2 s against chunks of ~ms): most checkpoints are submitted while one is running
    seen = []
    chk = cli._LatestCheck(lambda it: (time.sleep(0.2), seen.append(it), {"iteration": it})[-1])
    for it in range(1, 9):
        chk.submit(it)
        time.sleep(0.01)
    res = [r["iteration"] for r in chk.finished(wait=True)]
    chk.close()
    assert res == seen and res == sorted(res) and res[0] == 1 and res[-1] == 8 and len(res) < 8
    assert chk.skipped == 8 - len(res)
    # an error in a check reaches the training loop
    bad = cli._LatestCheck(lambda it: 1 / 0)
    bad.submit(1)
    with pytest.raises(ZeroDivisionError):
        list(bad.finished(wait=True))
    bad.close()


def test_compile_options_are_real_xla_options():
    """``--compile-options fast`` names XLA options that exist (XLA rejects an unknown name with "No such compile
    option", so a misspelt flag fails here rather than on the GPU) and changes nothing on the CPU."""
    import pytest

    from jaxaero.rl import cli

    assert cli.compile_options("fast", "cpu") == {} and cli.compile_options("auto", "gpu") == {}
    assert cli.compile_options("fast", "gpu") == cli.FAST_COMPILE_GPU
    assert cli.compile_options("graphs", "gpu") == cli.GRAPHS_GPU and cli.compile_options("graphs", "cpu") == {}
    with pytest.raises(ValueError, match="compile_options"):
        cli.compile_options("fastest", "gpu")
    with pytest.raises(Exception, match="No such compile option"):
        jax.jit(lambda x: x * 2).lower(1.0).compile({"xla_gpu_no_such_flag": 1})
    # an MLP layer's GEMM and tanh, as in the PPO networks: GPU options on the CPU are accepted, no effect
    f = jax.jit(lambda w, x: jnp.tanh(x @ w).sum(0))
    w, x = jax.random.normal(jax.random.PRNGKey(0), (12, 64)), jax.random.normal(jax.random.PRNGKey(1), (128, 12))
    low = f.lower(w, x)
    np.testing.assert_array_equal(np.asarray(low.compile()(w, x)),
                                  np.asarray(low.compile(dict(cli.FAST_COMPILE_GPU))(w, x)))
    # the command-buffer set's enum names are XLA's (an unknown one is "not a valid enum value")
    np.testing.assert_array_equal(np.asarray(low.compile()(w, x)), np.asarray(low.compile(dict(cli.GRAPHS_GPU))(w, x)))
    with pytest.raises(Exception, match="not a valid enum value"):
        low.compile({**cli.GRAPHS_GPU, "xla_gpu_enable_command_buffer": "FUSION,LOOPS"})


def test_cli_bad_input_is_one_line_naming_the_field(tmp_path, capsys):
    """Bad arguments stop before any work with the field and its allowed range (argparse: exit 2);
    the library's own checks (ValueError, FileNotFoundError) come out as one line, exit status 2."""
    import pytest

    for argv, field, rng in ((["--checkpoint-every", "0"], "--checkpoint-every", ">= 1"),
                             (["--iterations", "-3"], "--iterations", ">= 1"),
                             (["--stop-after", "x"], "--stop-after", ">= 0"),
                             (["--hover-threshold", "1.5"], "--hover-threshold", "(0.0, 1.0]"),
                             (["--hover-threshold", "nan"], "--hover-threshold", "(0.0, 1.0]")):
        with pytest.raises(SystemExit) as e:
            main(["train", "--preset", "tiny", "--out", str(tmp_path / "r"), *argv])
        assert e.value.code == 2
        err = capsys.readouterr().err
        assert field in err and rng in err, err
    assert not (tmp_path / "r").exists()              # nothing was started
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
