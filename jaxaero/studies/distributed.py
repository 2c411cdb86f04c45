"""Studies as multi-process programs with JAX's own runtime, ``jax.distributed``.

One process per host (or per GPU) runs the same program; :func:`initialize` connects them (a coordinator
address, the number of processes and this process's index, or ``jax.distributed``'s auto-detection on
SLURM, Open MPI and cloud TPU/GPU clusters). :func:`jaxaero.studies.montecarlo.montecarlo` (and with it
:func:`jaxaero.studies.roa.success_map`), :func:`jaxaero.studies.tuning.evaluate` and
:func:`jaxaero.rl.grid.run_grid` then split their work over the processes without any other change:

* the work is cut into *items* of a fixed size (a study's chunks of ``chunk`` rollouts, a grid's blocks
  of runs); item ``i`` belongs to process ``i mod P`` (:func:`owner`), which computes it with the same
  compiled program a single process uses for it -- so every number is bit-identical to a one-process run
  on the same backend (the item size, not the process count, fixes the program);
* the owner alone writes the item's file (atomically, :mod:`jaxaero.io`), so several writers never
  touch the same file and a resumed study finds each finished item exactly once;
* the items' results are exchanged at the end with one all-gather over the processes
  (:func:`gather_items`: the raw bytes of every array, so dtypes and values arrive unchanged), and every
  process returns the complete result.

Within a process, the local devices are used as before (``devices=...``: the item's batch split over
``jax.local_devices()``). The global device mesh of a multi-process run thus has two axes: processes
(items) and local devices (the batch of an item).

CPU: cross-process collectives on the CPU backend need an implementation; :func:`initialize` selects
``gloo`` (``jax_cpu_collectives_implementation``) before the backend starts. GPUs use NCCL.

The library reads no environment variable for this: everything comes in through :func:`initialize`'s
arguments, or from ``jax.distributed``'s own cluster auto-detection when they are left out.

:func:`launch_local` starts a script as ``P`` processes of one host joined through a local coordinator
(to try a multi-process program, or compare it with one process, on one machine).
"""

from __future__ import annotations

import socket
import subprocess
import sys
from collections.abc import Mapping, Sequence
from typing import Any, Optional

import jax
import numpy as np

__all__ = [
    "initialize",
    "shutdown",
    "process_count",
    "process_index",
    "is_multiprocess",
    "owner",
    "owned_items",
    "allgather",
    "allgather_sizes",
    "gather_items",
    "barrier",
    "all_ok",
    "free_port",
    "launch_local",
]


def initialize(
    coordinator_address: Optional[str] = None,
    num_processes: Optional[int] = None,
    process_id: Optional[int] = None,
    *,
    local_device_ids: Optional[Sequence[int]] = None,
    cpu_collectives: Optional[str] = "gloo",
    initialization_timeout: Optional[int] = None,
    heartbeat_timeout_seconds: Optional[int] = None,
) -> None:
    """Join this process to a multi-process program (``jax.distributed.initialize``).

    Call it first, before any computation (the backend must not exist yet), in every process.

    Args:
      coordinator_address: ``"host:port"`` of process 0's coordinator (any free port on process 0's host);
        None: auto-detected (SLURM, Open MPI, ...).
      num_processes: the number of processes P (>= 1); None: auto-detected.
      process_id: this process's index in ``[0, P)``; None: auto-detected.
      local_device_ids: the local devices (e.g. ``[k]`` for one GPU per process on a multi-GPU host);
        None: all of them, or the cluster's assignment.
      cpu_collectives: the CPU backend's cross-process collectives (``"gloo"``, ``"mpi"``) or None to keep
        JAX's setting; GPUs ignore it (NCCL).
      initialization_timeout: seconds to wait for every process to connect (None: JAX's default, 300).
      heartbeat_timeout_seconds: seconds after which a silent (dead) process is declared lost and the
        others are stopped (None: JAX's default, 100).
    """
    if num_processes is not None and (
        isinstance(num_processes, bool) or int(num_processes) != num_processes or num_processes < 1
    ):
        raise ValueError(f"num_processes = {num_processes!r} is invalid: must be an int >= 1")
    if process_id is not None:
        if isinstance(process_id, bool) or int(process_id) != process_id or process_id < 0:
            raise ValueError(f"process_id = {process_id!r} is invalid: must be an int >= 0")
        if num_processes is not None and process_id >= num_processes:
            raise ValueError(f"process_id = {process_id} is invalid: must be in [0, num_processes = {num_processes})")
    if coordinator_address is not None and (
        not isinstance(coordinator_address, str)
        or coordinator_address.rpartition(":")[2] == ""
        or not coordinator_address.rpartition(":")[2].isdigit()
    ):
        raise ValueError(f"coordinator_address = {coordinator_address!r} is invalid: must be 'host:port'")
    if cpu_collectives is not None:
        if cpu_collectives not in ("gloo", "mpi", "none"):
            raise ValueError(f"cpu_collectives = {cpu_collectives!r} is invalid: must be 'gloo', 'mpi', 'none' or None")
        jax.config.update("jax_cpu_collectives_implementation", cpu_collectives)
    kw: dict[str, Any] = {}
    for name, value in (
        ("coordinator_address", coordinator_address),
        ("num_processes", num_processes),
        ("process_id", process_id),
        ("initialization_timeout", initialization_timeout),
        ("heartbeat_timeout_seconds", heartbeat_timeout_seconds),
    ):
        if value is not None:
            kw[name] = value
    if local_device_ids is not None:
        kw["local_device_ids"] = list(local_device_ids)
    jax.distributed.initialize(**kw)


def shutdown() -> None:
    """Leave the multi-process program (``jax.distributed.shutdown``); a no-op in a single process."""
    if jax.process_count() > 1:
        jax.distributed.shutdown()


def process_count() -> int:
    """The number of processes P (1 without :func:`initialize`)."""
    return jax.process_count()


def process_index() -> int:
    """This process's index in ``[0, P)``."""
    return jax.process_index()


def is_multiprocess() -> bool:
    """True when more than one process takes part."""
    return jax.process_count() > 1


def owner(item: int, n_processes: Optional[int] = None) -> int:
    """The process that computes and writes ``item``: ``item mod P`` (round robin, so a resumed study's
    missing items stay spread over all processes)."""
    return int(item) % (jax.process_count() if n_processes is None else int(n_processes))


def owned_items(n_items: int) -> list[int]:
    """The items ``[0, n_items)`` this process owns."""
    p, P = jax.process_index(), jax.process_count()
    return list(range(p, int(n_items), P))


def barrier(name: str) -> None:
    """Wait until every process has reached the barrier ``name`` (a no-op in a single process)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils  # noqa: PLC0415

        multihost_utils.sync_global_devices(name)


def allgather(tree: Any) -> Any:
    """Every process's ``tree`` of arrays stacked on a new leading axis ``(P, ...)``, on every process.

    Each process must pass the same structure, shapes and dtypes. The arrays travel as raw bytes (one
    collective for the whole tree), so any dtype -- float64 without ``jax_enable_x64``, bool, uint64 --
    arrives bit for bit.
    """
    leaves, treedef = jax.tree_util.tree_flatten(tree)
    arrs = [np.ascontiguousarray(np.asarray(a)) for a in leaves]
    if jax.process_count() == 1:
        return jax.tree_util.tree_unflatten(treedef, [a[None] for a in arrs])
    from jax.experimental import multihost_utils  # noqa: PLC0415

    # a one-byte tail: the buffer is never empty
    buf = np.concatenate([a.reshape(-1).view(np.uint8) for a in arrs] + [np.zeros(1, np.uint8)])
    sizes = allgather_sizes(buf.size)
    if len(set(sizes)) != 1:
        raise ValueError(
            f"allgather: the processes passed different amounts of data {sizes} bytes: every "
            "process must pass the same structure, shapes and dtypes"
        )
    g = np.asarray(multihost_utils.process_allgather(buf))
    out, off = [], 0
    for a in arrs:
        nb = a.nbytes
        part = np.ascontiguousarray(g[:, off : off + nb])
        out.append(part.view(a.dtype).reshape((g.shape[0],) + a.shape))
        off += nb
    return jax.tree_util.tree_unflatten(treedef, out)


def allgather_sizes(size: int) -> list[int]:
    """Every process's integer ``size`` (a small all-gather of int32 values, for consistency checks)."""
    if jax.process_count() == 1:
        return [int(size)]
    from jax.experimental import multihost_utils  # noqa: PLC0415

    return [int(v) for v in np.asarray(multihost_utils.process_allgather(np.asarray([size], np.int32))).reshape(-1)]


def all_ok(error: Optional[BaseException], what: str) -> None:
    """Raise on every process if any process failed (``error`` not None on it), so that no process waits
    forever in a later collective for one that gave up; this process re-raises its own error."""
    flags = allgather_sizes(0 if error is None else 1)
    if error is not None:
        raise error
    bad = [p for p, f in enumerate(flags) if f]
    if bad:
        raise RuntimeError(f"{what}: process(es) {bad} failed (their own error says why); this process stops too")


def gather_items(n_items: int, local: Mapping[int, Any], template: Any) -> list[Any]:
    """The results of all items ``[0, n_items)`` in order, on every process.

    ``local`` maps each item this process owns (:func:`owned_items`) to its result, a tree of arrays
    with the structure, shapes and dtypes of ``template`` (a tree of ``jax.ShapeDtypeStruct`` or arrays):
    the same on every process, so that processes owning fewer items pad with zeros.
    """
    P, p = jax.process_count(), jax.process_index()
    mine = owned_items(n_items)
    if sorted(local) != mine:
        raise ValueError(f"gather_items: process {p} holds items {sorted(local)}, owns {mine}")
    if P == 1:
        return [local[i] for i in range(n_items)]
    per = -(-n_items // P)
    zeros = jax.tree_util.tree_map(lambda s: np.zeros(s.shape, s.dtype), template)
    stacked = [local[i] for i in mine] + [zeros] * (per - len(mine))
    tree = jax.tree_util.tree_map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *stacked)
    g = allgather(tree)  # leaves (P, per, ...)
    return [jax.tree_util.tree_map(lambda a, i=i: a[i % P, i // P], g) for i in range(n_items)]


def free_port() -> int:
    """A TCP port free on this host now, for a local coordinator (``f"127.0.0.1:{port}"``)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def launch_local(
    code: str, nproc: int, args: Sequence[str] = (), env: Optional[Mapping[str, str]] = None
) -> list[subprocess.Popen[str]]:
    """Start the Python script ``code`` (``python -c code``) as ``nproc`` processes of this host.

    Process ``r`` gets ``sys.argv[1:] = [r, nproc, port, *args]`` (strings), ``port`` one free port for
    all of them, so the script joins the program with ``initialize(f"127.0.0.1:{port}", nproc, r)``
    (or runs alone when ``nproc == 1``). ``env``: the processes' environment (default this process's).
    Their stdout and stderr are pipes (text): read them with ``communicate()``; the caller waits for them
    and kills those still running when it gives up.
    """
    if isinstance(nproc, bool) or int(nproc) != nproc or nproc < 1:
        raise ValueError(f"nproc = {nproc!r} is invalid: must be an int >= 1")
    port = str(free_port())
    return [
        subprocess.Popen(
            [sys.executable, "-c", code, str(r), str(nproc), port, *map(str, args)],
            env=None if env is None else dict(env),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for r in range(nproc)
    ]
