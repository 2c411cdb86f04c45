"""A Monte-Carlo study directory records what ran (controller, sampler, sizes) and refuses anything else;
its files are written atomically and damaged ones are named."""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxaero import io as jio
from jaxaero.studies import examples as ex
from jaxaero.studies import montecarlo as mc

REPO = pathlib.Path(__file__).resolve().parents[2]
K0 = np.asarray(ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1)))
K1 = np.asarray(ex.point_mass_lqr(jnp.zeros(4), jnp.log(1.0)))


def _scenario(K=K0):
    return ex.point_mass_scenario(jnp.asarray(K), t_final=1.0, dt=0.02)


def test_resume_with_another_controller_is_refused(tmp_path):
    """Same name, n, chunk, key, sampler; another gain: a resume would mix two studies (mean RMSE of the
    mix is neither study's), so it is refused, naming the controller; the same controller resumes."""
    key = jax.random.PRNGKey(2)
    kw = dict(chunk=4, out=tmp_path, progress=False)
    a = mc.montecarlo(_scenario(K0), ex.point_mass_sampler(), 8, key, **kw)
    b_alone = mc.montecarlo(_scenario(K1), ex.point_mass_sampler(), 8, key, chunk=4, progress=False)
    assert not np.allclose(a.metrics["rmse"], b_alone.metrics["rmse"])  # the two studies do differ
    with pytest.raises(ValueError, match="controller"):
        mc.montecarlo(_scenario(K1), ex.point_mass_sampler(), 8, key, **kw)
    # a rebuilt but equal controller (new arrays, new closures) is the same study
    again = mc.montecarlo(_scenario(K0.copy()), ex.point_mass_sampler(), 8, key, **kw)
    assert again.computed_chunks == 0
    np.testing.assert_array_equal(again.metrics["rmse"], a.metrics["rmse"])
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["controller"]["name"].endswith("point_mass_scenario.<locals>.controller")
    assert meta["controller"]["fingerprint"] == mc.fingerprint(_scenario(K0).controller)
    assert meta["sampler"]["name"].endswith("independent.<locals>.sampler")
    assert meta["n"] == 8 and meta["chunk"] == 4 and meta["key"] == [0, 2]


def test_controller_name_and_params_are_part_of_the_identity(tmp_path):
    key = jax.random.PRNGKey(0)
    sc = _scenario()
    kw = dict(chunk=4, out=tmp_path, progress=False)
    mc.montecarlo(sc, ex.point_mass_sampler(), 4, key, controller_name="lqr-a", controller_params={"K": K0}, **kw)
    with pytest.raises(ValueError, match="controller"):
        mc.montecarlo(sc, ex.point_mass_sampler(), 4, key, controller_name="lqr-b", controller_params={"K": K0}, **kw)
    with pytest.raises(ValueError, match="controller"):
        mc.montecarlo(
            sc,
            ex.point_mass_sampler(),
            4,
            key,
            controller_name="lqr-a",
            controller_params={"K": K0 * (1 + 1e-12)},
            **kw,
        )
    with pytest.raises(ValueError, match="n = "):
        mc.montecarlo(sc, ex.point_mass_sampler(), 5, key, controller_name="lqr-a", controller_params={"K": K0}, **kw)
    r = mc.montecarlo(sc, ex.point_mass_sampler(), 4, key, controller_name="lqr-a", controller_params={"K": K0}, **kw)
    assert r.computed_chunks == 0


def test_fingerprint_distinguishes_values_and_is_stable_across_processes():
    """Equal values give equal fingerprints (also in a fresh interpreter, where ids and string hashes
    differ); a changed gain entry, bound, or code does not."""
    f0 = mc.fingerprint(_scenario(K0).controller)
    assert f0 == mc.fingerprint(_scenario(np.array(K0)).controller)
    K2 = K0.copy()
    K2[0, 0] += 1e-9
    assert f0 != mc.fingerprint(_scenario(K2).controller)
    assert mc.fingerprint(ex.point_mass_sampler()) != mc.fingerprint(ex.point_mass_sampler(x0_box=1.5))
    assert mc.fingerprint(lambda x: x + 1) != mc.fingerprint(lambda x: x + 2)
    assert mc.fingerprint({"a": np.ones(2)}) != mc.fingerprint({"a": np.ones(2, np.float32)})
    code = textwrap.dedent("""
        import jax, jax.numpy as jnp, numpy as np
        jax.config.update("jax_enable_x64", True)
        from jaxaero.studies import examples as ex, montecarlo as mc
        K0 = np.asarray(ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1)))
        sc = ex.point_mass_scenario(jnp.asarray(K0), t_final=1.0, dt=0.02)
        print(mc.fingerprint(sc.controller), mc.fingerprint(ex.point_mass_sampler()), mc.fingerprint(sc.plant))
    """)
    env = dict(os.environ, PYTHONPATH=str(REPO), JAX_PLATFORMS="cpu", PYTHONHASHSEED="12345")
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    sc = _scenario(K0)
    assert p.stdout.split() == [f0, mc.fingerprint(ex.point_mass_sampler()), mc.fingerprint(sc.plant)]


def test_damaged_chunk_and_meta_raise_damaged_file_error_naming_the_file(tmp_path):
    key = jax.random.PRNGKey(1)
    kw = dict(chunk=4, out=tmp_path, progress=False)
    first = mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)
    chunk1 = tmp_path / "chunk_00001.npz"
    data = chunk1.read_bytes()
    chunk1.write_bytes(data[: len(data) // 2])  # a chunk cut short
    with pytest.raises(jio.DamagedFileError, match="chunk_00001.npz") as err:
        mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)
    assert err.value.path == chunk1
    chunk1.unlink()  # the advice: delete it, it is computed again
    r = mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)
    assert r.computed_chunks == 1
    np.testing.assert_array_equal(r.metrics["rmse"], first.metrics["rmse"])
    meta = tmp_path / "meta.json"
    text = meta.read_text()
    meta.write_text(text[: len(text) // 2])
    with pytest.raises(jio.DamagedFileError, match="meta.json"):
        mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)
    meta.write_text("")
    with pytest.raises(jio.DamagedFileError, match="meta.json.*empty"):
        mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)


def test_no_temporaries_remain_and_a_second_writer_is_kept_out(tmp_path):
    key = jax.random.PRNGKey(1)
    mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, chunk=4, out=tmp_path, progress=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == [".lock", "chunk_00000.npz", "chunk_00001.npz", "meta.json"], names
    with jio.directory_lock(tmp_path):  # another process writing this study
        with pytest.raises(RuntimeError, match="in use"):
            mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, chunk=4, out=tmp_path, progress=False)


def test_meta_written_before_the_identity_fields_still_checks_the_samples(tmp_path):
    """A study directory from before the controller/sampler record: those fields are not compared, but a
    chunk drawn by another sampler is still refused by its samples."""
    key = jax.random.PRNGKey(1)
    kw = dict(chunk=4, out=tmp_path, progress=False)
    mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw)
    meta = json.loads((tmp_path / "meta.json").read_text())
    for field in ("controller", "sampler", "scenario_callables"):
        del meta[field]
    jio.write_json(tmp_path / "meta.json", meta)
    assert mc.montecarlo(_scenario(), ex.point_mass_sampler(), 8, key, **kw).computed_chunks == 0
    with pytest.raises(ValueError, match="samples"):
        mc.montecarlo(_scenario(), ex.point_mass_sampler(x0_box=1.0), 8, key, **kw)
