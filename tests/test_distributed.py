"""Studies and the PPO grid as 2-process programs with jax.distributed on the CPU (gloo collectives),
compared bit for bit with one process.

Each case launches real processes: 2 workers joined through a local coordinator, and a single process
running the same code without jax.distributed. Every worker writes what it computed to its own file.
"""

import json
import os
import pathlib
import textwrap

import numpy as np
import pytest

from jaxaero.studies import distributed as dist

REPO = pathlib.Path(__file__).resolve().parents[1]

WORKER = textwrap.dedent("""
    import json, pathlib, sys
    rank, nproc, port, out, task = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], pathlib.Path(sys.argv[4]), sys.argv[5]
    import jax
    jax.config.update("jax_enable_x64", True)
    from jaxaero.studies import distributed as dist
    if nproc > 1:
        dist.initialize(f"127.0.0.1:{port}", nproc, rank, initialization_timeout=120,
                        heartbeat_timeout_seconds=10 if task == "die" else None)
    import jax.numpy as jnp, numpy as np
    from jaxaero import io as jio
    assert jax.process_count() == nproc and jax.process_index() == rank
    res = {}
    if task == "study":
        from jaxaero.studies import examples as ex, montecarlo as mc, roa, tuning
        K = ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1))
        sc = ex.point_mass_scenario(K, t_final=1.0, dt=0.02, noise=True)
        computed = []
        r = mc.montecarlo(sc, ex.point_mass_sampler(noise_std=0.01), 22, jax.random.PRNGKey(3), chunk=4,
                          out=out / "mc", progress=False, on_chunk=lambda c, m: computed.append(c))
        res.update({"mc:" + k: v for k, v in r.metrics.items()})
        res.update({"mcs:" + k: v for k, v in r.samples.items()})
        res["summary"] = np.frombuffer(json.dumps(r.summary(), sort_keys=True).encode(), np.uint8)
        res["computed_here"] = np.asarray(sorted(computed), int)
        res["computed_all"] = np.asarray([r.computed_chunks])
        pts, axes = roa.grid([-2.5, -2.0], [2.5, 2.0], [5, 4])
        m = roa.success_map(ex.pendulum_scenario(t_final=2.0), {}, lambda p: p, pts, axes=axes, chunk=3,
                            out=out / "roa", progress=False)
        res["roa"] = m.success
        res["roa_ss"] = m.result.metrics["ss_error"]
        samples, keys = tuning.draw_samples(ex.point_mass_sampler(), 10, jax.random.PRNGKey(4))
        ev = tuning.evaluate(ex.point_mass_scenario(None, t_final=1.0, dt=0.02), {"K": K}, samples, keys, chunk=3)
        res.update({"ev:" + k: v for k, v in ev.items()})
    elif task in ("die", "after_death"):
        import os
        from jaxaero.studies import examples as ex, montecarlo as mc
        K = ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1))
        sc = ex.point_mass_scenario(K, t_final=1.0, dt=0.02)

        def killed(c, m):
            if task == "die" and rank == 1 and c == 3:
                os._exit(9)                  # process 1 dies abruptly right after writing its chunk 3
        r = mc.montecarlo(sc, ex.point_mass_sampler(), 40, jax.random.PRNGKey(6), chunk=4, out=out / "mc",
                          progress=False, on_chunk=killed)
        res.update({"mc:" + k: v for k, v in r.metrics.items()})
        res["computed_all"] = np.asarray([r.computed_chunks])
    elif task == "grid":
        from jaxaero.rl import ppo
        from jaxaero.rl.grid import run_grid
        from jaxaero.thesis import ch6
        cfg = ppo.preset("tiny", "rc", num_iterations=2)
        g = run_grid(cfg, [ch6.grid()[0], ch6.grid()[26]], seeds=2, hover_n=3, block=2)  # the same block width in both
        res.update({k: np.asarray(g[k]) for k in ("v_avg", "hover_rate", "run_success", "combo_success")})
    jio.save_npz(out / f"result_{nproc}_{rank}.npz", **res)
    dist.shutdown()
""")


def _run(task: str, out: pathlib.Path, nproc: int, timeout: float = 600) -> list[tuple[int, str]]:
    """Run the worker in ``nproc`` processes (1: plain, no jax.distributed); each one's exit code and stderr."""
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu")
    procs = dist.launch_local(WORKER, nproc, [str(out), task], env)
    done = []
    try:
        for p in procs:
            _, err = p.communicate(timeout=timeout)
            done.append((p.returncode, err))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return done


def _launch(task: str, out: pathlib.Path, nproc: int, timeout: float = 600) -> list[dict]:
    """:func:`_run`, asserting success; every process's results."""
    for rc, err in _run(task, out, nproc, timeout):
        assert rc == 0, err[-3000:]
    results = []
    for r in range(nproc):
        with np.load(out / f"result_{nproc}_{r}.npz") as z:
            results.append({k: z[k] for k in z.files})
    return results


def _assert_identical(a: dict, b: dict, skip=()):
    assert sorted(set(a) - set(skip)) == sorted(set(b) - set(skip))
    for k in a:
        if k in skip:
            continue
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        # bit for bit (NaN-safe: compare the bytes)
        assert a[k].tobytes() == b[k].tobytes(), k


@pytest.fixture(scope="module")
def study_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("dist_study")
    one = _launch("study", base / "one", 1)[0]
    two = _launch("study", base / "two", 2)
    return base, one, two


def test_two_process_study_roa_and_evaluation_are_bit_identical_to_one_process(study_runs):
    _, one, two = study_runs
    per_process = ("computed_here",)
    for r in two:  # every process returns the whole result
        _assert_identical(one, r, skip=per_process)
    assert len(one["mc:rmse"]) == 22 and one["roa"].shape == (20,)
    assert np.isfinite(one["mc:rmse"]).all()
    # each of the 6 chunks was computed exactly once, by its owner (chunk k on process k mod 2)
    assert two[0]["computed_here"].tolist() == [0, 2, 4] and two[1]["computed_here"].tolist() == [1, 3, 5]
    assert one["computed_all"].tolist() == [6] and two[0]["computed_all"].tolist() == [6]


def test_two_process_files_equal_one_process_files(study_runs):
    """The chunk files and meta.json of the 2-process study are the ones one process writes, byte for byte in
    their arrays; no temporary file is left."""
    base, _, _ = study_runs
    for sub in ("mc", "roa"):
        a, b = base / "one" / sub, base / "two" / sub
        names = sorted(p.name for p in a.iterdir())
        assert names == sorted(p.name for p in b.iterdir())
        assert not [n for n in names if n.endswith(".tmp")]
        assert json.loads((a / "meta.json").read_text()) == json.loads((b / "meta.json").read_text())
        for name in names:
            if name.endswith(".npz"):
                with np.load(a / name) as za, np.load(b / name) as zb:
                    assert za.files == zb.files
                    for k in za.files:
                        assert za[k].tobytes() == zb[k].tobytes(), (name, k)


def test_two_process_resume_computes_only_the_missing_chunks(study_runs, tmp_path):
    """Chunks 1 and 4 removed (one owned by each process): the 2-process resume recomputes just those, and
    the result is still the one-process result."""
    base, one, _ = study_runs
    import shutil

    shutil.copytree(base / "two", tmp_path / "res")
    for c in (1, 4):
        (tmp_path / "res" / "mc" / f"chunk_{c:05d}.npz").unlink()
    for f in (tmp_path / "res").glob("result_*"):
        f.unlink()
    two = _launch("study", tmp_path / "res", 2)
    assert two[0]["computed_here"].tolist() == [4] and two[1]["computed_here"].tolist() == [1]
    assert two[0]["computed_all"].tolist() == [2]
    for r in two:
        _assert_identical(one, r, skip=("computed_here", "computed_all"))


def test_a_damaged_chunk_on_one_process_stops_both(study_runs, tmp_path):
    """Process 1's chunk cut short: process 1 names the file, process 0 stops too instead of waiting."""
    base, _, _ = study_runs
    import shutil

    shutil.copytree(base / "two" / "mc", tmp_path / "mc")
    p = tmp_path / "mc" / "chunk_00003.npz"
    p.write_bytes(p.read_bytes()[:100])
    (rc0, err0), (rc1, err1) = _run("study", tmp_path, 2, timeout=300)
    assert rc1 != 0 and "DamagedFileError" in err1 and "chunk_00003.npz" in err1
    assert rc0 != 0 and "process(es) [1] failed" in err0


def test_two_process_grid_equals_one_process_per_run():
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        one = _launch("grid", pathlib.Path(d) / "one", 1)[0]
        two = _launch("grid", pathlib.Path(d) / "two", 2)
    assert one["v_avg"].shape == (2, 2, 2)
    for r in two:
        _assert_identical(one, r)


def test_a_killed_process_stops_the_other_and_the_study_resumes_identically(tmp_path):
    """Process 1 dies (os._exit) after its chunk 3: process 0 is stopped by jax.distributed's heartbeat
    check; every chunk written before is complete, and one process resumes the study to the result of an
    uninterrupted run."""
    (rc0, err0), (rc1, _) = _run("die", tmp_path / "killed", 2, timeout=400)
    assert rc1 == 9 and rc0 != 0
    assert "heartbeat" in err0 or "unhealthy" in err0
    done = sorted(p.name for p in (tmp_path / "killed" / "mc").glob("chunk_*.npz"))
    assert {"chunk_00001.npz", "chunk_00003.npz"} <= set(done) and "chunk_00005.npz" not in done
    resumed = _launch("after_death", tmp_path / "killed", 1)[0]
    fresh = _launch("after_death", tmp_path / "fresh", 1)[0]
    assert resumed["computed_all"][0] == 10 - len(done)
    _assert_identical(fresh, resumed, skip=("computed_all",))
