"""Atomic, exact checkpoints of a PPO run (config as JSON, every array bit for bit in one .npz).

Layout of a run directory::

    config.json     the PPOConfig (with its EnvConfig), the seed and the preset name
    ckpt.npz        the flattened RunnerState (params, Adam states, env states, PRNG key, iteration)
                    and the metrics history up to that iteration

Writes go to a temporary file in the same directory followed by ``os.replace``, so a run killed at any
moment leaves either the previous or the new checkpoint, never a torn one. Arrays are stored raw
(no pickle), and the pytree structure is rebuilt from the config, so a resumed run continues from
exactly the same bits. (No orbax/flax on this machine; the format is plain NumPy.)
"""

from __future__ import annotations

import dataclasses
import json
import os
import pathlib
import tempfile

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero.rl.envs import EnvConfig
from jaxaero.rl.ppo import PPOConfig, make_train

__all__ = ["config_to_dict", "config_from_dict", "save", "load", "write_json_atomic", "CKPT", "CONFIG"]

CKPT = "ckpt.npz"
CONFIG = "config.json"


def config_to_dict(config: PPOConfig) -> dict:
    return dataclasses.asdict(config)


def _tuplify(d: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def config_from_dict(d: dict) -> PPOConfig:
    d = dict(d)
    env = EnvConfig(**_tuplify(d.pop("env")))
    return PPOConfig(env=env, **_tuplify(d))


def _atomic_write(path: pathlib.Path, write) -> None:
    path = pathlib.Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp creates 0600; checkpoints are ordinary files
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_json_atomic(path, obj) -> None:
    _atomic_write(pathlib.Path(path), lambda f: f.write(json.dumps(obj, indent=2).encode()))


def save(run_dir, runner_state, metrics_history: dict | None = None, meta: dict | None = None) -> None:
    """Write ``runner_state`` (and the metrics history, stacked per key) to ``run_dir/ckpt.npz`` atomically."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    leaves = jax.tree_util.tree_leaves(jax.device_get(runner_state))
    arrays = {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)}
    for k, v in (metrics_history or {}).items():
        arrays[f"metric_{k}"] = np.asarray(v)
    arrays["meta"] = np.frombuffer(json.dumps(meta or {}).encode(), dtype=np.uint8)
    _atomic_write(run_dir / CKPT, lambda f: np.savez(f, **arrays))


def read_arrays(path):
    """``(leaves, metrics_history, meta)`` stored in a checkpoint file by :func:`save`: the runner-state
    arrays in order (numpy), the metric histories and the meta dict."""
    with np.load(path) as z:
        n = sum(k.startswith("leaf_") for k in z.files)
        leaves = [z[f"leaf_{i:05d}"] for i in range(n)]
        metrics = {k[7:]: z[k] for k in z.files if k.startswith("metric_")}
        meta = json.loads(bytes(z["meta"]).decode()) if "meta" in z.files else {}
    return leaves, metrics, meta


def restore(template, leaves, path=CKPT):
    """``leaves`` (from :func:`read_arrays`) as a pytree of ``template``'s structure (e.g. from
    ``jax.eval_shape`` of the runner state's init, vmapped or not), each leaf checked against the
    template's shape and dtype; ``path`` names the checkpoint in the errors."""
    tl = jax.tree_util.tree_leaves(template)
    if len(leaves) != len(tl):
        raise ValueError(f"checkpoint {path} holds {len(leaves)} runner-state arrays; this jaxaero's runner state "
                         f"for its config has {len(tl)}: it was written by another version of jaxaero")
    for t, x in zip(tl, leaves):
        if t.shape != x.shape or t.dtype != x.dtype:
            raise ValueError(f"checkpoint {path} does not match its config: leaf {t.shape} {t.dtype} "
                             f"vs stored {x.shape} {x.dtype}")
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), [jnp.asarray(x) for x in leaves])


def load(run_dir):
    """``(config, runner_state, metrics_history, meta)`` from a run directory."""
    run_dir = pathlib.Path(run_dir)
    cfg_path, ck_path = run_dir / CONFIG, run_dir / CKPT
    if not cfg_path.exists() or not ck_path.exists():
        raise FileNotFoundError(f"{run_dir} is not a jaxaero run directory (needs {CONFIG} and {CKPT})")
    info = json.loads(cfg_path.read_text())
    config = config_from_dict(info["config"])
    train = make_train(config)
    template = jax.eval_shape(train.init, jax.random.PRNGKey(0))
    leaves, metrics, meta = read_arrays(ck_path)
    runner_state = restore(template, leaves, ck_path)
    return config, runner_state, metrics, {**info, **meta}
