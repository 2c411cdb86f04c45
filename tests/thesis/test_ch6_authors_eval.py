"""``jaxaero reproduce ch6-authors-eval`` end to end on a tiny trained study: each JSON row is its own run's
policy flown separately, the per-reward counts and the best policy follow from the rows, the files are written."""

import jax
import numpy as np
import pytest

from jaxaero import cli, io
from jaxaero.rl import evaluate_authors as ea
from jaxaero.thesis import ch6_authors as ca
from jaxaero.thesis import ch6_authors_eval as ce


def test_summarise_and_eval_commands_on_a_tiny_study(tmp_path, capsys):
    preset = {"epochs": 1, "plant": "rlschool", "substeps": 9, "rollout_unroll": 1, "num_steps": 48}
    preset["env_episode_actions"] = 15
    runs = [("ra", 0, 0), ("rc", 1, 0), ("rc", 2, 0), ("rc", 1, 3)]
    _, log0, _ = ca.train(ca.config(**preset), runs, tmp_path / "study" / "run", chunk=1, preset=preset)
    # ch6-authors --summarise: the results of the stored study without training, the training's device kept
    io.write_json(tmp_path / "study" / "ch6_authors.json", {"device": "elsewhere", "runs": []})
    assert cli.main(["reproduce", "ch6-authors", "--out", str(tmp_path / "study"), "--summarise"]) == 0
    s = io.read_json(tmp_path / "study" / "ch6_authors.json")
    assert s["device"] == "elsewhere" and s["epochs_done"] == 1 and s["preset"] == preset
    assert s == {**ca.summarise(runs, log0), **{k: s[k] for k in ("device", "epochs_done", "preset")}}
    ok = [str(t["set"]) for t in s["table6_1"]["sets"] if t["success"]]  # set 3 is not in the thesis's table
    assert f"Table 6.1: {len(ok)} of 1 sets succeed: {', '.join(ok) or 'none'}" in capsys.readouterr().out
    assert (tmp_path / "study" / "fig6_6_authors.png").stat().st_size > 1000
    argv = ["reproduce", "ch6-authors-eval", "--run", str(tmp_path / "study"), "--out", str(tmp_path / "ev")]
    argv += ["--hover-n", "2", "--hover-t", "0.3", "--fig8-t", "0.2", "--batch", "3", "--grid"]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "hover test: 4 runs x 4 starts" in printed and "rc: from p0" in printed
    res = io.read_json(tmp_path / "ev" / "ch6_authors_eval.json")
    assert [(r["reward"], r["seed"], r["set"]) for r in res["runs"]] == runs
    assert res["epochs"] == 1 and res["plant"] == "rlschool" and "--grid" in res["command"]
    # every row is the run's own policy, flown on its own (the batches of 3 padded the last one)
    cfg, _, rs, log = ca.load(tmp_path / "study" / "run")
    for i, row in enumerate(res["runs"]):
        p = jax.tree_util.tree_map(lambda a: a[i], rs.params)
        h = ea.hover_test(ea.mean_policy(p), cfg.env, ea.hover_starts(2), t_final=0.3, trajectories=False)
        f8 = ea.figure8_tracking(ea.mean_policy(p), cfg.env, t_final=0.2)
        for j, name in enumerate(ce.STARTS):
            assert row[name]["final_pos_err"] == pytest.approx(float(h["final_pos_err"][j]), rel=1e-5, abs=1e-7)
            assert row[name]["stayed_up"] is bool(h["stayed_up"][j])
        assert row["perturbed_success_rate"] == pytest.approx(float(np.mean(h["success"][2:])))
        assert row["fig8_rmse"] == pytest.approx(float(f8["rmse"]), rel=1e-5)
        assert row["train_end_mean_last100"] == pytest.approx(float(log["v_avg"][i, 0]))
    # per reward: the set-0 runs only; the best policy has the highest training return
    rc = res["per_reward"]["rc"]
    assert list(res["per_reward"]) == ["ra", "rc"] and rc["n_runs"] == 2
    best = 1 if log["v_avg"][1, 0] >= log["v_avg"][2, 0] else 2
    assert rc["best"]["seed"] == runs[best][1] and rc["best"]["fig8_rmse"] == res["runs"][best]["fig8_rmse"]
    assert rc["p0"]["n_stayed_up"] == sum(res["runs"][i]["p0"]["stayed_up"] for i in (1, 2))
    ups = [res["runs"][i]["p0"]["final_pos_err"] for i in (1, 2) if res["runs"][i]["p0"]["stayed_up"]]
    if ups:
        assert rc["p0"]["final_pos_err"]["median"] == pytest.approx(float(np.median(ups)))
    assert res["per_set"]["3"]["n_runs"] == 1 and res["per_set"]["3"]["thesis_set"] is None
    assert res["pd_fig8"]["rmse"] == pytest.approx(float(ea.pd_figure8(0.2)["rmse"]))
    assert set(res["smallest_oscillation_from_p0"]) == set(ce.OSCILLATION)
    for f in ("fig6_7_10_authors.png", "fig6_11_authors.png"):
        assert (tmp_path / "ev" / f).stat().st_size > 1000


def test_eval_command_help_and_errors(tmp_path, capsys):
    with pytest.raises(SystemExit):
        ce.main(["--help"])
    assert "example:\n  jaxaero reproduce ch6-authors-eval --run" in capsys.readouterr().out
    with pytest.raises(FileNotFoundError, match="no ch6-authors study"):
        ce.study_dir(tmp_path)
    with pytest.raises(SystemExit) as e:
        cli.main(["reproduce", "ch6-authors-eval", "--run", str(tmp_path), "--hover-t", "0"])
    assert e.value.code == 2 and "--hover-t: must be a number > 0" in capsys.readouterr().err
