"""The Monte-Carlo study over 4 forced host devices equals the single-device study.

The forced device count must be set before jax is imported, so the sharded run happens in a subprocess.
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap

import numpy as np
import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_enable_x64", True)
    from jaxaero.studies import examples as ex, montecarlo as mc, sharding
    assert len(jax.devices()) == 4, jax.devices()
    K = ex.point_mass_lqr(jnp.zeros(4), jnp.log(0.1))
    sc = ex.point_mass_scenario(K, t_final=2.0, dt=0.02)
    samp = ex.point_mass_sampler()
    key = jax.random.PRNGKey(5)
    out = {}
    # 4 devices, chunk 16 (4 rollouts per device; 30 rollouts: the last chunk is padded)
    r4 = mc.montecarlo(sc, samp, 30, key, chunk=16, devices=4, progress=False)
    # 1 device with the same per-device batch (4): the same per-device program
    r1s = mc.montecarlo(sc, samp, 30, key, chunk=4, progress=False)
    # 1 device, same chunk 16
    r1 = mc.montecarlo(sc, samp, 30, key, chunk=16, progress=False)
    # the sharded function really places shards on 4 devices
    mesh = sharding.batch_mesh(4)
    f = sharding.shard_batch(lambda i: {"d": i * 2.0}, mesh)
    y = f(np.arange(8))
    out["n_shards"] = len(y["d"].addressable_shards)
    out["shard_devices"] = sorted(str(s.device) for s in y["d"].addressable_shards)
    for name, r in (("r4", r4), ("r1s", r1s), ("r1", r1)):
        out[name] = {k: np.asarray(v, float).tolist() for k, v in r.metrics.items()}
    json.dump(out, sys.stdout)
""")


@pytest.fixture(scope="module")
def sharded_run():
    env = dict(
        os.environ, PYTHONPATH=str(REPO), XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu"
    )
    p = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=400)
    assert p.returncode == 0, p.stderr[-3000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_four_devices_identical_to_one(sharded_run):
    r4, r1s, r1 = sharded_run["r4"], sharded_run["r1s"], sharded_run["r1"]
    assert len(r4["rmse"]) == 30
    for ref in (r1s, r1):
        # flags agree exactly
        for k in ("diverged", "singular"):
            np.testing.assert_array_equal(np.array(r4[k]), np.array(ref[k]), err_msg=k)
        # XLA compiles the shard_map program with other fusions (FMA contraction, reduction order)
        # than the single-device one: values agree to rounding, not bit for bit (measured <= 5e-16
        # relative); a mis-assigned key or sample would differ at O(1)
        for k in r4:
            np.testing.assert_allclose(np.array(r4[k]), np.array(ref[k]), rtol=1e-13, atol=0, err_msg=k)


def test_shards_live_on_four_devices(sharded_run):
    assert sharded_run["n_shards"] == 4
    assert len(set(sharded_run["shard_devices"])) == 4


def test_batch_mesh_validation():
    import jax

    from jaxaero.studies import sharding

    with pytest.raises(ValueError, match="devices"):
        sharding.batch_mesh(len(jax.devices()) + 1)
    f = sharding.shard_batch(lambda i: i, sharding.batch_mesh(1))
    np.testing.assert_array_equal(np.asarray(f(np.arange(3))), np.arange(3))
