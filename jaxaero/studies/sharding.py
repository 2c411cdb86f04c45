"""Scale a batched study over devices with JAX's own sharding.

The batch (rollout index) axis is split over a one-dimensional :class:`jax.sharding.Mesh` with axis
name ``"batch"``; :func:`shard_batch` wraps a batched function ``fn(idx (B,)) -> pytree of (B, ...)``
with ``jax.shard_map`` so that each device runs ``fn`` on its own ``B / n_devices`` slice (no
cross-device communication: rollouts are independent).

Single host: ``devices="all"`` uses ``jax.devices()``. Multiple processes
(:func:`jaxaero.studies.distributed.initialize` on every process): the studies split their chunks over
the processes and shard each chunk over the process's own devices (``batch_mesh(..., local=True)``);
a mesh over several processes' devices also works here -- the index array is then assembled as a global
array with ``jax.make_array_from_callback`` (each process supplies its addressable shards) and the
outputs are gathered to every process with ``multihost_utils.process_allgather``. On CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4``
(set before importing jax) gives four host devices to test with.
"""

from __future__ import annotations

from typing import Any, Callable, Optional

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from jaxaero import _xla

__all__ = ["batch_mesh", "shard_batch", "AXIS"]

AXIS = "batch"


def batch_mesh(devices: Any = "all", *, local: bool = False) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices``: ``"all"``, an int (first k devices) or a list.

    ``local``: choose among this process's devices (``jax.local_devices()``) instead of all processes'
    (``jax.devices()``); the same in a single process. A multi-process study splits its chunks over the
    processes and each chunk's batch over a local mesh (:mod:`jaxaero.studies.distributed`)."""
    all_devs = jax.local_devices() if local else jax.devices()
    if devices is None or (isinstance(devices, str) and devices == "all"):
        devs = all_devs
    elif isinstance(devices, int):
        if not 1 <= devices <= len(all_devs):
            raise ValueError(
                f"devices = {devices} is invalid: must be in [1, {len(all_devs)}] (jax.devices() has {len(all_devs)})"
            )
        devs = all_devs[:devices]
    else:
        devs = list(devices)
        if not devs:
            raise ValueError("devices is invalid: an empty device list")
    return Mesh(np.asarray(devs), (AXIS,))


def shard_batch(fn: Callable, mesh: Optional[Mesh] = None) -> Callable:
    """``jit(shard_map(fn))`` over the leading (batch) axis of the input and of every output leaf.

    ``fn(idx)`` must be batch-local (e.g. a ``vmap``); the batch size must be a multiple of the mesh
    size. Returns a function of a host array ``idx (B,)``; its outputs are addressable on this process.
    """
    mesh = batch_mesh() if mesh is None else mesh
    spec = P(AXIS)
    # check_vma=False: the rollouts' scans start from replicated constants (e.g. the `valid` flag) and
    # become device-varying; every output is per-device anyway, so the variance check adds nothing
    # jaxaero._xla.jit: jax.jit with the compile options the single-device path uses (same programs,
    # so sharded and single-device results stay identical)
    mapped = _xla.jit(jax.shard_map(fn, mesh=mesh, in_specs=spec, out_specs=spec, check_vma=False))
    sharding = NamedSharding(mesh, spec)
    nd = mesh.devices.size
    # a mesh of this process's devices alone (every mesh of a single process; a multi-process study's
    # per-process mesh) needs no cross-process assembly or gather
    is_local = all(d.process_index == jax.process_index() for d in mesh.devices.flat)

    def call(idx: jax.Array) -> jax.Array:
        idx_np = np.asarray(idx)
        if idx_np.shape[0] % nd:
            raise ValueError(
                f"batch size {idx_np.shape[0]} is invalid: must be a multiple of the {nd} devices of the mesh"
            )
        if is_local:
            garr = jax.device_put(jnp.asarray(idx_np), sharding)
        else:  # multi-host: every process holds the full (small) index array and serves its shards
            garr = jax.make_array_from_callback(idx_np.shape, sharding, lambda sl: idx_np[sl])
        outs = mapped(garr)
        if not is_local:
            from jax.experimental import multihost_utils  # noqa: PLC0415

            outs = multihost_utils.process_allgather(outs, tiled=True)
        return outs

    return call
