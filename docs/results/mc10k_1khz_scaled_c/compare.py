"""The same QSF_0 1 kHz study evaluated two ways, paired scenario by scenario: the QSF in generated C
(this directory, ``--backend c``) and in XLA (``../mc10k_1khz_scaled``, the chunks it has).

    python docs/results/mc10k_1khz_scaled_c/compare.py > docs/results/mc10k_1khz_scaled_c/c_vs_xla.json
    python docs/results/mc10k_1khz_scaled_c/compare.py A B    # any two such study directories (A as "c")

Both studies draw rollout ``i`` from ``fold_in(PRNGKey(0), i)``, so the samples must be identical
(checked: bit for bit on one platform, to a few ulps across platforms); the controllers are the same to rounding, so the classifications should agree except where a
trajectory is chaotic near the divergence boundary.
"""
import glob
import json
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def load(d):
    fs = sorted(glob.glob(os.path.join(d, "QSF_0", "chunk_*.npz")))
    out = {}
    for f in fs:
        z = np.load(f)
        for k in z.files:
            out.setdefault(k, []).append(z[k])
    return {k: np.concatenate(v) for k, v in out.items()}


a, b = (sys.argv[1:3] if len(sys.argv) >= 3 else (HERE, os.path.join(HERE, "..", "mc10k_1khz_scaled")))
c = load(a)
x = load(b)
n = min(len(c["m:diverged"]), len(x["m:diverged"]))
if n == 0:
    sys.exit("no overlapping chunks")
# same bits on one platform; across platforms (a GPU study against a CPU one) the samples' affine maps
# round differently where the GPU fuses a multiply-add: allow a few ulps, and report the largest difference
samples_max = 0.0
for k in c:
    if k.startswith("s:"):
        d = np.abs(c[k][:n] - x[k][:n])
        assert np.all(d <= 8 * np.finfo(np.float64).eps * np.maximum(1.0, np.abs(x[k][:n]))), f"samples differ: {k}"
        samples_max = max(samples_max, float(d.max()))


def cls(m, tol=0.1):
    stable = ~m["m:diverged"][:n] & ~m["m:singular"][:n]
    ok = stable & (m["m:ss_error"][:n] <= tol)
    return stable, ok


sc, oc = cls(c)
sx, ox = cls(x)
both = sc & sx
rel = np.abs(c["m:rmse"][:n][both] - x["m:rmse"][:n][both]) / np.maximum(np.abs(x["m:rmse"][:n][both]), 1e-300)
res = {
    "a": os.path.relpath(a, HERE), "b": os.path.relpath(b, HERE),
    "n_paired": int(n),
    "samples_identical": samples_max == 0.0, "samples_max_abs_diff": samples_max,
    "stable_c": int(sc.sum()), "stable_xla": int(sx.sum()),
    "success_c": int(oc.sum()), "success_xla": int(ox.sum()),
    "stable_disagree": int((sc != sx).sum()), "success_disagree": int((oc != ox).sum()),
    "diverged_disagree": int((c["m:diverged"][:n] != x["m:diverged"][:n]).sum()),
    "singular_disagree": int((c["m:singular"][:n] != x["m:singular"][:n]).sum()),
    "rmse_rel_diff_stable": {"median": float(np.median(rel)), "p99": float(np.percentile(rel, 99)),
                             "max": float(rel.max())},
}
print(json.dumps(res, indent=1))
