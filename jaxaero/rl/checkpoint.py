"""Exact checkpoints of a PPO run and the identity of its run directory.

Layout of a run directory (written by :func:`jaxaero.rl.training.train`)::

    config.json     what was asked for: the PPOConfig (with its EnvConfig), the seed, the preset and
                    reward names, the chunk length, and the run's identity (``run_id``, a random id
                    drawn when the run starts, and ``config_hash``, a hash of everything that fixes
                    the trained bits)
    ckpt.npz        the flattened RunnerState (params, Adam states, env states, PRNG key, iteration),
                    the metrics history up to that iteration and a meta dict holding the same
                    ``run_id`` and ``config_hash``
    train_log.json  hover checks, time to hover and one record per process that trained the run

Every file is written atomically (:mod:`jaxaero.io`), so a run killed at any moment leaves either the
previous or the new checkpoint, never a torn one. Arrays are stored raw (no pickle), and the pytree
structure is rebuilt from the config, so a resumed run continues from exactly the same bits.

A checkpoint is only restored under the config it belongs to: :func:`read_checkpoint` compares its
``run_id`` and ``config_hash`` with ``config.json``'s, and :func:`read_run_info` recomputes the hash
from the stored config, so a hand-edited or foreign ``config.json`` is refused too. Everything that
cannot be used (truncated, empty, corrupt, foreign, an unknown config key) raises
:class:`jaxaero.io.DamagedFileError` naming the file and what to do.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib
import uuid
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxaero import io
from jaxaero.rl.envs import AuthorsEnvConfig, EnvConfig
from jaxaero.rl.ppo import PPOConfig, RunnerState, make_train

__all__ = [
    "config_to_dict",
    "config_from_dict",
    "save",
    "load",
    "write_json_atomic",
    "read_arrays",
    "restore",
    "new_run_info",
    "read_run_info",
    "read_checkpoint",
    "config_hash",
    "CKPT",
    "CONFIG",
    "LOG",
]

CKPT = "ckpt.npz"
CONFIG = "config.json"
LOG = "train_log.json"

# config keys of earlier versions that no longer exist (compile-time experiments and unrolling knobs): a stored
# run that has them is read without them (its runner state is checked against this version's when restored)
_RETIRED = {PPOConfig: ("joint_epochs", "flat_optimizer", "init"), EnvConfig: ("physics_unroll",)}


def config_to_dict(config: PPOConfig) -> dict[str, Any]:
    """``config`` (with its EnvConfig) as a JSON-ready dict."""
    return dataclasses.asdict(config)


def _build(cls: type, d: dict[str, Any], path: pathlib.Path | None) -> Any:
    fields = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(d) - fields - set(_RETIRED.get(cls, ())))
    if unknown:
        raise io.DamagedFileError(
            path or CONFIG,
            f"unknown {cls.__name__} key(s) {', '.join(map(repr, unknown))}",
            "it was written by another version of jaxaero or edited by hand; train a new run or restore the file",
        )
    kw = {k: tuple(v) if isinstance(v, list) else v for k, v in d.items() if k in fields}
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise io.DamagedFileError(
            path or CONFIG, f"invalid {cls.__name__}: {exc}", "train a new run or restore the file"
        ) from None


def config_from_dict(d: dict[str, Any], path: pathlib.Path | None = None) -> PPOConfig:
    """The PPOConfig stored by :func:`config_to_dict`; :class:`jaxaero.io.DamagedFileError` (naming ``path``)
    on an unknown key or an invalid value."""
    if not isinstance(d, dict) or not isinstance(d.get("env"), dict):
        raise io.DamagedFileError(
            path or CONFIG,
            "no PPO configuration in it (needs a 'config' with an 'env')",
            "train a new run or restore the file",
        )
    d = dict(d)
    env_d = d.pop("env")
    # the authors' environment is told apart by its plant (the (6.23) hover env has none)
    env_cls = AuthorsEnvConfig if "plant" in env_d else EnvConfig
    env = _build(env_cls, env_d, path)
    return _build(PPOConfig, {**d, "env": env}, path)


def config_hash(config: dict[str, Any], seed: int, checkpoint_every: int) -> str:
    """A hash of what fixes a run's bits: the stored config (without ``num_iterations``: a run may be
    extended), the seed and the chunk length (chunks are aligned to its multiples)."""
    ident = {
        "config": {k: v for k, v in config.items() if k != "num_iterations"},
        "seed": seed,
        "checkpoint_every": checkpoint_every,
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:32]


def new_run_info(config: PPOConfig, seed: int, checkpoint_every: int, **extra: Any) -> dict[str, Any]:
    """The content of ``config.json`` for a new run: config, seed, chunk length, ``extra`` (preset,
    reward), a fresh ``run_id`` and the ``config_hash``."""
    cfg = json.loads(json.dumps(config_to_dict(config)))  # tuples -> lists, as stored
    return {
        "config": cfg,
        "seed": seed,
        "checkpoint_every": checkpoint_every,
        **extra,
        "run_id": uuid.uuid4().hex,
        "config_hash": config_hash(cfg, seed, checkpoint_every),
    }


def write_json_atomic(path: str | os.PathLike[str], obj: Any) -> None:
    """``obj`` as JSON onto ``path`` atomically (:func:`jaxaero.io.write_json`)."""
    io.write_json(path, obj)


def read_run_info(run_dir: str | os.PathLike[str]) -> tuple[PPOConfig, dict[str, Any]]:
    """``(config, info)`` from ``run_dir/config.json``, its identity checked.

    ``FileNotFoundError`` if there is none; :class:`jaxaero.io.DamagedFileError` if it is truncated, not
    a run's config, has an unknown key, or no longer matches its own ``config_hash`` (edited by hand).
    """
    path = pathlib.Path(run_dir) / CONFIG
    advice = "it cannot be resumed or evaluated; train a new run (jaxaero train --force replaces the directory)"
    info = io.read_json(path, "run configuration", advice)
    if not isinstance(info, dict) or not all(k in info for k in ("config", "seed", "checkpoint_every")):
        raise io.DamagedFileError(
            path, "not a jaxaero run configuration (needs config, seed, checkpoint_every)", advice
        )
    seed, every = info["seed"], info["checkpoint_every"]
    if not (isinstance(seed, int) and 0 <= seed < 2**64 and isinstance(every, int) and every >= 1):
        raise io.DamagedFileError(path, f"invalid seed {seed!r} or checkpoint_every {every!r}", advice)
    config = config_from_dict(info["config"], path)
    if "config_hash" in info and info["config_hash"] != config_hash(info["config"], seed, every):
        raise io.DamagedFileError(
            path,
            "its config, seed or checkpoint_every were changed after the run started "
            "(they no longer match its config_hash)",
            "restore the file, or start a new run with the new settings",
        )
    return config, info


def save(
    run_dir: str | os.PathLike[str],
    runner_state: RunnerState,
    metrics_history: dict[str, Any] | None = None,
    meta: dict[str, Any] | None = None,
) -> None:
    """Write ``runner_state`` (and the metrics history, stacked per key, and ``meta``) to ``run_dir/ckpt.npz``
    atomically."""
    run_dir = pathlib.Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    leaves = jax.tree_util.tree_leaves(jax.device_get(runner_state))
    arrays: dict[str, Any] = {f"leaf_{i:05d}": np.asarray(x) for i, x in enumerate(leaves)}
    for k, v in (metrics_history or {}).items():
        arrays[f"metric_{k}"] = np.asarray(v)
    arrays["meta"] = np.frombuffer(json.dumps(meta or {}).encode(), dtype=np.uint8)
    io.save_npz(run_dir / CKPT, **arrays)


_CKPT_ADVICE = (
    "delete it to restart the run from iteration 0 under its config.json, or train a new run "
    "(jaxaero train --force replaces the directory)"
)


def read_arrays(path: str | os.PathLike[str]) -> tuple[list[Any], dict[str, Any], dict[Any, Any]]:
    """``(leaves, metrics_history, meta)`` stored in a checkpoint file by :func:`save`: the runner-state
    arrays in order (numpy), the metric histories and the meta dict. Every array is read in full, so a
    truncated, empty or corrupt file raises :class:`jaxaero.io.DamagedFileError` here."""
    path = pathlib.Path(path)
    z = io.load_npz(path, "checkpoint", _CKPT_ADVICE)
    n = sum(k.startswith("leaf_") for k in z)
    names = [f"leaf_{i:05d}" for i in range(n)]
    if n == 0 or any(k not in z for k in names):
        raise io.DamagedFileError(path, "not a jaxaero checkpoint (no runner-state arrays leaf_00000...)", _CKPT_ADVICE)
    try:
        meta = json.loads(bytes(z["meta"]).decode()) if "meta" in z else {}
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise io.DamagedFileError(path, "its meta record is corrupt", _CKPT_ADVICE) from None
    if not isinstance(meta, dict):
        raise io.DamagedFileError(path, "its meta record is not a dict", _CKPT_ADVICE)
    metrics = {k[7:]: v for k, v in z.items() if k.startswith("metric_")}
    return [z[k] for k in names], metrics, meta


def restore(template: Any, leaves: list[Any], path: str | os.PathLike[str] = CKPT) -> Any:
    """``leaves`` (from :func:`read_arrays`) as a pytree of ``template``'s structure (e.g. from
    ``jax.eval_shape`` of the runner state's init, vmapped or not), each leaf checked against the
    template's shape and dtype; ``path`` names the checkpoint in the errors
    (:class:`jaxaero.io.DamagedFileError`)."""
    tl = jax.tree_util.tree_leaves(template)
    if len(leaves) != len(tl):
        raise io.DamagedFileError(
            path,
            f"holds {len(leaves)} runner-state arrays; this jaxaero's runner state for "
            f"its config has {len(tl)}: it was written by another version of jaxaero",
            "resume it with that version, or train a new run",
        )
    for t, x in zip(tl, leaves):
        if t.shape != x.shape or t.dtype != x.dtype:
            raise io.DamagedFileError(
                path,
                f"does not match its config: leaf {t.shape} {t.dtype} vs stored {x.shape} {x.dtype}",
                "train a new run",
            )
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), [jnp.asarray(x) for x in leaves])


def read_checkpoint(
    run_dir: str | os.PathLike[str], config: PPOConfig, info: dict[str, Any], template: Any | None = None
) -> tuple[RunnerState, dict[str, Any], dict[str, Any]] | None:
    """``(runner_state, metrics_history, meta)`` of ``run_dir/ckpt.npz``, or None when there is none yet.

    The checkpoint must belong to ``info`` (``config.json``): the same ``run_id``, ``config_hash``,
    seed and chunk length (runs written before run ids existed carry none, and match by seed and chunk
    length); otherwise :class:`jaxaero.io.DamagedFileError`. ``template``: the runner state's shapes
    (default: from ``config``).
    """
    path = pathlib.Path(run_dir) / CKPT
    if not path.exists():
        return None
    leaves, metrics, meta = read_arrays(path)
    for k in ("run_id", "config_hash", "seed", "checkpoint_every"):
        if (k in info or k in meta) and meta.get(k) != info.get(k):
            raise io.DamagedFileError(
                path, f"belongs to another run: its {k} is {meta.get(k)!r}, {CONFIG}'s is {info.get(k)!r}", _CKPT_ADVICE
            )
    if template is None:
        template = jax.eval_shape(make_train(config).init, jax.random.PRNGKey(0))
    rs = restore(template, leaves, path)
    it = int(rs.iteration)
    if meta.get("iteration", it) != it or any(len(v) != it for v in metrics.values()):
        raise io.DamagedFileError(
            path,
            f"is inconsistent: iteration {it}, meta {meta.get('iteration')!r}, "
            f"history lengths {sorted({len(v) for v in metrics.values()})}",
            _CKPT_ADVICE,
        )
    return rs, metrics, meta


def load(run_dir: str | os.PathLike[str]) -> tuple[PPOConfig, RunnerState, dict[str, Any], dict[str, Any]]:
    """``(config, runner_state, metrics_history, meta)`` from a run directory (its config and checkpoint
    checked to belong together)."""
    run_dir = pathlib.Path(run_dir)
    cfg_path, ck_path = run_dir / CONFIG, run_dir / CKPT
    if not cfg_path.exists() or not ck_path.exists():
        raise FileNotFoundError(
            f"{run_dir} is not a jaxaero run directory with a checkpoint (needs {CONFIG} and {CKPT})"
        )
    config, info = read_run_info(run_dir)
    got = read_checkpoint(run_dir, config, info)
    if got is None:  # removed since the check above
        raise FileNotFoundError(f"{run_dir} has no checkpoint {CKPT}")
    rs, metrics, meta = got
    return config, rs, metrics, {**info, **meta}
