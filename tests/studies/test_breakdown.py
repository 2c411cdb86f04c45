"""divergence_breakdown recovers known dependences of a failure flag on synthetic samples."""

import itertools

import numpy as np
import pytest

from jaxaero.studies import breakdown as B


def _uniform(n, d, seed):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(n, d))


def test_roc_auc_equals_pairwise_definition_with_ties():
    rng = np.random.default_rng(1)
    s = rng.integers(0, 5, size=60).astype(float)  # many ties
    y = rng.random(60) < 0.4
    pos, neg = s[y], s[~y]
    brute = np.mean([1.0 if a > b else 0.5 if a == b else 0.0 for a, b in itertools.product(pos, neg)])
    assert B.roc_auc(s, y) == pytest.approx(brute, abs=1e-12)
    assert B.roc_auc(-s, y) == pytest.approx(1 - brute, abs=1e-12)
    assert np.isnan(B.roc_auc(s, np.zeros(60, bool)))


def test_logistic_dependence_is_recovered():
    # P(fail) = sigmoid(-1 + 3 x1 - 2 x2); x3 is irrelevant
    n = 40000
    X = _uniform(n, 3, 0)
    p = 1 / (1 + np.exp(-(-1 + 3 * X[:, 0] - 2 * X[:, 1])))
    y = np.random.default_rng(2).random(n) < p
    bd = B.divergence_breakdown(y, {"x1": X[:, 0], "x2": X[:, 1], "x3": X[:, 2]}, depth=1)
    lg = bd["logistic"]
    per_unit = {k: lg["coef"][k] / lg["std"][k] for k in lg["coef"]}
    assert per_unit["x1"] == pytest.approx(3.0, abs=0.15)
    assert per_unit["x2"] == pytest.approx(-2.0, abs=0.15)
    assert abs(per_unit["x3"]) < 0.1
    b0 = lg["intercept"] - sum(lg["coef"][k] * lg["mean"][k] / lg["std"][k] for k in lg["coef"])
    assert b0 == pytest.approx(-1.0, abs=0.1)
    assert bd["ranking"][:2] == ["x1", "x2"]
    assert bd["auc"]["x3"]["x"] == pytest.approx(0.5, abs=0.02)
    assert bd["auc"]["x1"]["x"] > 0.7 and bd["auc"]["x2"]["x"] < 0.35
    r1 = bd["binned"]["x1"]["rate"]
    assert all(a < b for a, b in zip(r1, r1[1:]))  # monotone in x1
    assert sum(bd["binned"]["x1"]["n"]) == n
    assert bd["tree"]["feature"] == "x1"


def test_tree_recovers_a_threshold_rule_and_abs_auc_a_symmetric_one():
    # fail iff x1 > 0.3 and x2 < 0 (labels flipped on 3 %); |x3| > 0.8 is a symmetric second cause
    n = 20000
    X = _uniform(n, 4, 3)
    rule = (X[:, 0] > 0.3) & (X[:, 1] < 0.0)
    flip = np.random.default_rng(4).random(n) < 0.03
    y = rule ^ flip
    feats = {f"x{j + 1}": X[:, j] for j in range(4)}
    bd = B.divergence_breakdown(y, feats, depth=2, min_leaf=200)
    t = bd["tree"]
    assert t["feature"] == "x1" and t["threshold"] == pytest.approx(0.3, abs=0.05)
    assert t["right"]["feature"] == "x2" and t["right"]["threshold"] == pytest.approx(0.0, abs=0.05)
    leaves = {r[0]: r for r in bd["rules"]}
    hot = [r for k, r in leaves.items() if "x1 >" in k and "x2 <=" in k]
    assert len(hot) == 1 and hot[0][3] > 0.9
    assert all(r[3] < 0.1 for k, r in leaves.items() if r is not hot[0])
    assert sum(r[1] for r in bd["rules"]) == n

    y2 = np.abs(X[:, 2]) > 0.8
    bd2 = B.divergence_breakdown(y2, feats, depth=1, min_leaf=100)
    assert bd2["ranking"][0] == "x3"
    assert bd2["auc"]["x3"]["x"] == pytest.approx(0.5, abs=0.03)  # sign carries nothing
    assert bd2["auc"]["x3"]["abs"] > 0.99  # the magnitude separates
    assert "x3" in B.breakdown_markdown(bd2, label="sym")


def test_bad_bins_depth_and_leaf_size_are_refused_with_their_name():
    X = _uniform(200, 2, 7)
    feats = {"a": X[:, 0], "b": X[:, 1]}
    y = X[:, 0] > 0
    for kw, match in ((dict(bins=0), "bins = 0"), (dict(depth=-1), "depth = -1"), (dict(min_leaf=0), "min_leaf = 0")):
        with pytest.raises(ValueError, match=match):
            B.divergence_breakdown(y, feats, **kw)
