"""Training a PPO run in a run directory: chunks, checkpoints, resume, hover checks, the log.

:func:`train` is what ``jaxaero train`` runs. It trains in chunks of ``checkpoint_every`` iterations
(one compiled ``lax.scan`` of :func:`jaxaero.rl.ppo.make_train`'s ``run`` per chunk) and writes an
exact checkpoint after every chunk (:mod:`jaxaero.rl.checkpoint`). Chunks are aligned to multiples
of ``checkpoint_every`` from iteration 0 and the checkpoint holds every bit of the runner state, so a
resumed run equals the uninterrupted one bit for bit on the CPU. Progress goes to
``progress_fn(iteration, metrics)`` (as Brax's trainers report); nothing here prints.

A run directory has an identity and an owner:

* identity: ``config.json`` holds what was asked for (config, seed, chunk length, preset and reward
  names) with a ``run_id`` and a ``config_hash``; the checkpoint and the log carry the same, and a
  resume refuses a checkpoint or log of another run (:class:`jaxaero.io.DamagedFileError`);
* owner: the process training a run holds the directory's lock (:func:`jaxaero.io.directory_lock`), so
  a second process on the same directory fails at once (:class:`jaxaero.io.DirectoryInUseError`);
  a new run refuses a directory that already holds one unless ``force``, which builds the new run in a
  sibling directory and swaps it in (:func:`jaxaero.io.replace_directory`).

The log (``train_log.json``) is appended to: every hover check and the first time to hover survive a
resume, and each process that trained the run adds one record to ``segments`` (where it started, how
far it got, its timing, and how it ended: ``finished``, ``stopped``, ``hover``, ``interrupted``,
``failed``). Times of the hover checks count training wall time over all segments.

Interrupts (Ctrl-C): the last finished chunk is saved (it usually is already), the log is written,
compilations still running in the background are waited for (a process that exits during an XLA
compile aborts), and :class:`TrainingInterrupted` is raised. The directory can then be resumed,
whatever the moment of the interrupt, including during the first compilation (a run without a
checkpoint resumes from iteration 0 under its ``config.json``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import pathlib
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

from jaxaero import io
from jaxaero.rl import checkpoint as ck

__all__ = ["train", "seed_key", "check_seed", "default_checkpoint_every", "TrainingInterrupted", "SEED_LIMIT",
           "ProgressFn"]

#: seeds are integers in ``[0, SEED_LIMIT)``: both 32-bit halves go into the PRNG key (:func:`seed_key`)
SEED_LIMIT = 2**64

#: ``progress_fn(iteration, metrics)``: ``metrics`` always holds ``num_iterations`` (the run's total);
#: after a chunk also ``v_avg``, ``env_steps_per_s`` and ``chunk_iterations``; after a hover check
#: ``hover_success_rate``. Called once before the first compilation with the iteration resumed from.
ProgressFn = Callable[[int, dict], None]

# iterations per chunk (and hover check) by preset when none is given: gpu chunks are short enough for
# frequent checks and long enough to amortise a chunk's launch
_PRESET_CHECKPOINT_EVERY = {"gpu": 10}


class TrainingInterrupted(KeyboardInterrupt):
    """Training was interrupted (SIGINT); the message says what the run directory holds and how to go on.
    A ``KeyboardInterrupt``, so code that handles Ctrl-C keeps doing so."""


def check_seed(seed: Any) -> int:
    """``seed`` as an ``int`` in ``[0, SEED_LIMIT)``, else ``ValueError`` naming the allowed range."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(f"seed = {seed!r} is invalid: must be an integer in [0, 2**64 - 1] "
                         f"(0 <= seed <= {SEED_LIMIT - 1})")
    return seed


def seed_key(seed: int):
    """The PRNG key of a run's ``seed``, from all 64 bits of it (two seeds never share a key).

    With the default threefry implementation this is the raw key ``[seed >> 32, seed & 0xffffffff]``,
    which is what ``jax.random.PRNGKey(seed)`` gives for every seed below 2**32 (so those runs keep
    their bits) and, unlike it without 64-bit mode, also for larger seeds. Another default PRNG
    implementation gets ``fold_in(PRNGKey(low half), high half)`` (for seeds of 2**32 and above).
    """
    import jax  # noqa: PLC0415
    import jax.numpy as jnp  # noqa: PLC0415

    check_seed(seed)
    hi, lo = seed >> 32, seed & 0xFFFFFFFF
    if jax.config.jax_default_prng_impl == "threefry2x32":
        return jnp.array([hi, lo], dtype=jnp.uint32)
    key = jax.random.PRNGKey(lo)
    return jax.random.fold_in(key, hi) if hi else key


def default_checkpoint_every(config, preset: str | None = None) -> int:
    """Iterations per chunk when none is given: 10 for the gpu preset, else a tenth of the run (1..20)."""
    return _PRESET_CHECKPOINT_EVERY.get(preset, max(1, min(20, config.num_iterations // 10 or 1)))


# ----------------------------------------------------------------------------------------------
# owning a run directory


def _not_writable(path: pathlib.Path, exc: OSError) -> PermissionError:
    return PermissionError(f"cannot write into {path} ({exc.strerror or exc}); choose a directory you can write to")


def _probe_writable(path: pathlib.Path) -> None:
    """Fail now, before any training, if files cannot be created in ``path`` (a read-only directory)."""
    try:
        fd, tmp = tempfile.mkstemp(dir=path, prefix=".write-probe.", suffix=".tmp")
        os.close(fd)
        os.unlink(tmp)
    except PermissionError as exc:
        raise _not_writable(path, exc) from None


def _make_dir(path: pathlib.Path) -> None:
    if path.exists() and not path.is_dir():
        raise FileExistsError(f"{path} exists and is not a directory; choose another output directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except PermissionError as exc:
        raise _not_writable(path.parent, exc) from None
    except (FileExistsError, NotADirectoryError):
        raise FileExistsError(f"cannot create {path}: a part of the path is a file") from None


def _entries(path: pathlib.Path) -> list[str]:
    return sorted(p.name for p in path.iterdir() if p.name != ".lock")


@contextlib.contextmanager
def _own(path: pathlib.Path, *, new: bool, force: bool = False,
         populate: Callable[[pathlib.Path], None] | None = None) -> Iterator[pathlib.Path]:
    """Hold ``path``'s lock for the block. ``new``: ``path`` may not exist or be empty, or (``force``) hold a run,
    which is then replaced in one step by a directory that ``populate(dir)`` fills."""
    if new:
        _make_dir(path)
    elif not (path / ck.CONFIG).is_file():
        raise FileNotFoundError(f"{path} is not a jaxaero run directory (no {ck.CONFIG}); start a new run there")
    _probe_writable(path)
    with io.directory_lock(path):
        io.remove_stale_temporaries(path)
        if not new:
            yield path
            return
        held = _entries(path)
        if not held:
            populate(path)
            yield path
            return
        if not force:
            what = "a run" if any(n in held for n in (ck.CONFIG, ck.CKPT, ck.LOG)) else f"files ({', '.join(held[:5])})"
            raise FileExistsError(f"{path} already holds {what}; continue it with --resume {path}, replace it with "
                                  "--force, or choose another output directory")
        if not any(n in held for n in (ck.CONFIG, ck.CKPT, ck.LOG)):
            raise FileExistsError(f"{path} is not empty and holds no jaxaero run ({', '.join(held[:5])}); --force "
                                  "only replaces run directories: choose another output directory")
        # the new run is built beside the old one and swapped in, so the path always names a whole run
        tmp = pathlib.Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".new.tmp"))
        try:
            with io.directory_lock(tmp):   # its lock file moves with it: the new run is locked from the start
                populate(tmp)
                io.replace_directory(tmp, path)
                yield path
        finally:
            if tmp.exists():
                import shutil  # noqa: PLC0415

                shutil.rmtree(tmp, ignore_errors=True)


# ----------------------------------------------------------------------------------------------
# background compilations (never left running at exit) and Ctrl-C handling


class _Compiles:
    """XLA compilations in threads (XLA releases the GIL, so they overlap the main thread's work).

    The threads are not daemons and :meth:`join` waits for them through Ctrl-C: a process that exits while
    a compilation runs aborts (``terminate called ...``, status 134)."""

    def __init__(self) -> None:
        self.threads: list[threading.Thread] = []

    def start(self, make: Callable[[], Any], done: Callable[[], None] | None = None) -> Callable[[], Any]:
        box: dict = {}

        def work():
            try:
                box["v"] = make()
                if done is not None:
                    done()
            except BaseException as e:  # noqa: BLE001  (re-raised by get())
                box["e"] = e

        th = threading.Thread(target=work, name="jaxaero-compile")
        th.start()
        self.threads.append(th)

        def get():
            th.join()
            if "e" in box:
                raise box["e"]
            return box["v"]

        return get

    def join(self) -> None:
        for th in self.threads:
            while th.is_alive():
                try:
                    th.join()
                except KeyboardInterrupt:
                    continue


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """No second Ctrl-C while an interrupted run saves itself (only the main thread can set handlers)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


# ----------------------------------------------------------------------------------------------
# the log


def _read_log(path: pathlib.Path, info: dict, done: int) -> dict:
    """The run's earlier log (its hover checks up to the checkpoint's iteration ``done``), or a new one."""
    fresh = {"run_id": info.get("run_id"), "time_to_hover_s": None, "hover_checks": [], "segments": []}
    if not path.exists():
        return fresh
    advice = "delete it to resume without the earlier hover checks"
    log = io.read_json(path, "training log", advice)
    if not isinstance(log, dict) or not isinstance(log.get("hover_checks", []), list):
        raise io.DamagedFileError(path, "not a jaxaero training log", advice)
    if log.get("run_id") != info.get("run_id"):
        raise io.DamagedFileError(path, f"belongs to another run (run_id {log.get('run_id')!r}, {ck.CONFIG}'s "
                                        f"{info.get('run_id')!r})", advice)
    log = {**fresh, **log}
    log["hover_checks"] = [c for c in log["hover_checks"] if c.get("iteration", 0) <= done]
    if log.get("hover_iteration") is not None and log["hover_iteration"] > done:
        for k in ("time_to_hover_s", "hover_unix_s", "time_to_hover_cpu_s", "hover_iteration"):
            log[k] = None
    if not log["segments"] and "wall_s" in log:   # a log written before segments existed: one earlier segment
        log["segments"] = [{"wall_s": log["wall_s"], "cpu_s": log.get("cpu_s", 0.0), "iterations": done}]
    return log


# ----------------------------------------------------------------------------------------------
# train


def _validate(config, resume, seed, num_iterations, checkpoint_every, stop_after, hover_threshold) -> None:
    if (config is None) == (resume is None):
        raise ValueError("train needs either config (a new run) or resume (a run directory to continue), not both")
    if config is not None:
        check_seed(seed)
    for name, v, lo in (("num_iterations", num_iterations, 1), ("checkpoint_every", checkpoint_every, 1),
                        ("stop_after", stop_after, 0)):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < lo):
            raise ValueError(f"{name} = {v!r} is invalid: must be an integer >= {lo}")
    if not 0.0 < hover_threshold <= 1.0:
        raise ValueError(f"hover_threshold = {hover_threshold!r} is invalid: must be in (0, 1]")


def train(run_dir: os.PathLike | str, config=None, *, seed: int = 0, resume: os.PathLike | str | None = None,
          force: bool = False, labels: dict | None = None, num_iterations: int | None = None,
          checkpoint_every: int | None = None, stop_after: int | None = None, hover_check: bool = False,
          hover_threshold: float = 0.95, stop_on_hover: bool = False,
          progress_fn: ProgressFn | None = None) -> dict:
    """Train a new run (``config``, ``seed``) in ``run_dir``, or continue the run in ``resume``.

    Args:
      run_dir: the run directory. A new run needs it absent or empty, or ``force`` (an existing run there
        is replaced in one step; a non-empty directory that holds no run is never replaced). With
        ``resume`` equal to it, the run continues in place; with another ``resume``, that run is copied
        here first (same rules as a new run) and continues here.
      config: a :class:`jaxaero.rl.ppo.PPOConfig` for a new run (None with ``resume``).
      seed: integer in ``[0, 2**64)``; all of it goes into the key (:func:`seed_key`).
      labels: extra fields of ``config.json`` (``preset``, ``reward``), part of the run's identity.
      num_iterations: the run's total iterations (default the config's; on resume, extends or shortens it).
      checkpoint_every: iterations per chunk and checkpoint (new runs; default
        :func:`default_checkpoint_every`); a resume keeps the run's.
      stop_after: stop (checkpointed, resumable) once this many iterations are done (0: set up only).
      hover_check: run the hover test (:func:`jaxaero.rl.evaluate.make_hover_rate`) on every checkpoint;
        the first whose success rate is ``>= hover_threshold`` sets ``time_to_hover_s``;
        ``stop_on_hover`` ends the run there.
      progress_fn: ``progress_fn(iteration, metrics)`` (:data:`ProgressFn`).

    Returns the log (``train_log.json``'s content) with ``run_dir`` and ``status``. Raises ``ValueError``
    for bad arguments before anything is written, :class:`jaxaero.io.DamagedFileError` for a damaged or
    foreign file, ``FileExistsError``/``PermissionError`` for a directory that cannot be used,
    :class:`jaxaero.io.DirectoryInUseError` while another process trains in it, and
    :class:`TrainingInterrupted` on Ctrl-C (after saving).
    """
    _validate(config, resume, seed, num_iterations, checkpoint_every, stop_after, hover_threshold)
    run_dir = pathlib.Path(run_dir)
    if config is not None:
        every = checkpoint_every or default_checkpoint_every(config, (labels or {}).get("preset"))
        if num_iterations is not None:
            config = dataclasses.replace(config, num_iterations=num_iterations)
        info = ck.new_run_info(config, seed, every, **(labels or {}))
        owner = _own(run_dir, new=True, force=force, populate=lambda d: ck.write_json_atomic(d / ck.CONFIG, info))
    else:
        src = pathlib.Path(resume)
        if src.exists() and run_dir.exists() and src.samefile(run_dir):
            owner = _own(run_dir, new=False)
        else:
            ck.read_run_info(src)   # a damaged source fails before the copy is made

            def populate(d):
                for name in (ck.CONFIG, ck.CKPT, ck.LOG):
                    if (src / name).exists():
                        io.write_bytes(d / name, (src / name).read_bytes())

            if not (src / ck.CONFIG).is_file():
                raise FileNotFoundError(f"{src} is not a jaxaero run directory (no {ck.CONFIG})")
            owner = _own(run_dir, new=True, force=force, populate=populate)
    with owner as d:
        return _train_owned(d, resumed=config is None, num_iterations=num_iterations,
                            checkpoint_every=checkpoint_every, stop_after=stop_after, hover_check=hover_check,
                            hover_threshold=hover_threshold, stop_on_hover=stop_on_hover, progress_fn=progress_fn)


def _train_owned(d: pathlib.Path, *, resumed, num_iterations, checkpoint_every, stop_after, hover_check,
                 hover_threshold, stop_on_hover, progress_fn) -> dict:
    """:func:`train` in the directory ``d``, whose lock this process holds and whose config.json is written."""
    t_start, c_start, u_start = time.perf_counter(), time.process_time(), time.time()
    timing: dict = {}
    mark = lambda name: timing.setdefault(name, round(time.perf_counter() - t_start, 4))  # noqa: E731
    import jax  # noqa: PLC0415
    import numpy as np  # noqa: PLC0415

    from jaxaero.rl import ppo  # noqa: PLC0415

    backend = jax.default_backend()
    config, info = ck.read_run_info(d)
    every = info["checkpoint_every"]
    if resumed and checkpoint_every is not None and checkpoint_every != every:
        raise ValueError(f"checkpoint_every = {checkpoint_every} is invalid for this run: its chunks are {every} "
                         "iterations (fixed when it started, so that a resumed run equals an uninterrupted one)")
    train_fns = ppo.make_train(config)
    key = seed_key(info["seed"])
    rs_shape = jax.eval_shape(train_fns.init, key)
    restored = ck.read_checkpoint(d, config, info, template=rs_shape)
    rs, history = (restored[0], {k: list(np.asarray(v).tolist()) for k, v in restored[1].items()}) \
        if restored is not None else (None, {})
    done = int(rs.iteration) if rs is not None else 0
    if num_iterations is not None and num_iterations != config.num_iterations:
        if num_iterations < done:
            raise ValueError(f"num_iterations = {num_iterations} is invalid: the run has done {done} iterations")
        config = dataclasses.replace(config, num_iterations=num_iterations)
        info = {**info, "config": {**info["config"], "num_iterations": num_iterations}}
        ck.write_json_atomic(d / ck.CONFIG, info)  # the hash leaves num_iterations out: the identity stays
    log = _read_log(d / ck.LOG, info, done)
    total = config.num_iterations
    stop_at = total if stop_after is None else min(total, stop_after)
    result = lambda status: {"run_dir": str(d), **log, "status": status}  # noqa: E731
    hovered = stop_on_hover and log["time_to_hover_s"] is not None
    if done >= stop_at or hovered:   # nothing to train: nothing is compiled or written
        return result("finished" if done >= total else "hover" if hovered else "stopped")

    prior_wall = sum(s.get("wall_s", 0.0) for s in log["segments"])
    prior_cpu = sum(s.get("cpu_s", 0.0) for s in log["segments"])
    seg = {"start_unix_s": u_start, "start_iteration": done, "iterations": done, "backend": backend,
           "status": "running", "timing": timing}
    log["segments"].append(seg)
    log.setdefault("start_unix_s", u_start)
    log.update(backend=backend, checkpoint_every=every)
    steps_per_it = config.steps_per_iteration
    t_save = t_check = 0.0
    state = {"done": done, "saved": done, "rs": rs, "history": history}

    def write_log(status: str) -> None:
        wall, cpu = time.perf_counter() - t_start, time.process_time() - c_start
        timing.update(hover_checks_s=round(t_check, 4), checkpoint_saves_s=round(t_save, 4))
        seg.update(iterations=state["saved"], wall_s=wall, cpu_s=cpu, status=status)
        it = state["saved"]
        log.update(iterations=it, env_steps=it * steps_per_it, agent_steps=it * config.num_envs * config.num_steps,
                   wall_s=prior_wall + wall, cpu_s=prior_cpu + cpu, timing=timing, status=status)
        ck.write_json_atomic(d / ck.LOG, log)

    def save() -> None:
        nonlocal t_save
        t = time.perf_counter()
        hist = state["history"]
        ck.save(d, state["rs"], {k: np.asarray(v) for k, v in hist.items()},
                {"iteration": state["done"], "seed": info["seed"], "checkpoint_every": every,
                 "run_id": info.get("run_id"), "config_hash": info.get("config_hash")})
        state["saved"] = state["done"]
        t_save += time.perf_counter() - t

    chunk = lambda k: min(every - k % every, total - k)  # noqa: E731  (aligned to multiples of `every`)
    compiles = _Compiles()
    try:
        write_log("running")   # the segment is on record before the first compile
        if progress_fn is not None:
            progress_fn(done, {"num_iterations": total})
        # the first chunk's compile is the longest: trace and lower it here, then compile it, the hover check
        # and the init in parallel (tracing holds the GIL; XLA's compilation does not)
        run_jit = jax.jit(train_fns.run, static_argnums=1)
        low = run_jit.lower(rs_shape, chunk(done))
        mark("lower_first_chunk_s")
        exes = {chunk(done): compiles.start(low.compile, lambda: mark("compile_first_chunk_s"))}
        if hover_check:
            from jaxaero.rl import evaluate  # noqa: PLC0415

            hover_exe = compiles.start(lambda: evaluate.make_hover_rate(config.env).lower(rs_shape.params).compile(),
                                       lambda: mark("compile_hover_check_s"))
        if state["rs"] is None:
            state["rs"] = jax.block_until_ready(jax.jit(train_fns.init)(key))
        mark("init_s")
        stop = False
        t0 = time.perf_counter()
        while state["done"] < stop_at and not stop:
            n = chunk(state["done"])
            if n not in exes:
                exes[n] = compiles.start(run_jit.lower(rs_shape, n).compile)
            rs, m = exes[n]()(state["rs"])
            m = jax.device_get(m)
            t1 = time.perf_counter()
            dt, t0 = t1 - t0, t1
            hist = {**state["history"]}
            for k, v in m.items():
                hist[k] = hist.get(k, []) + np.asarray(v).tolist()
            state.update(rs=rs, history=hist, done=int(rs.iteration))   # one update: a Ctrl-C sees old or new
            mark("first_chunk_done_s")
            save()
            if progress_fn is not None:
                progress_fn(state["done"], {"num_iterations": total, "v_avg": float(m["v_avg"][-1]),
                                            "env_steps_per_s": n * steps_per_it / max(dt, 1e-9),
                                            "chunk_iterations": n})
            if hover_check:
                t = time.perf_counter()
                rate = float(hover_exe()(rs.params))
                now = time.perf_counter()
                t_check += now - t
                wall, cpu = prior_wall + now - t_start, prior_cpu + time.process_time() - c_start
                log["hover_checks"].append({"iteration": state["done"], "success_rate": rate, "wall_s": wall,
                                            "cpu_s": cpu, "check_s": now - t, "unix_s": time.time()})
                if rate >= hover_threshold and log["time_to_hover_s"] is None:
                    log.update(time_to_hover_s=wall, hover_unix_s=time.time(), time_to_hover_cpu_s=cpu,
                               hover_iteration=state["done"])
                    stop = stop_on_hover
                if progress_fn is not None:
                    progress_fn(state["done"], {"num_iterations": total, "hover_success_rate": rate})
            write_log("running")
        status = "hover" if stop else "finished" if state["done"] >= total else "stopped"
        compiles.join()
        write_log(status)
        return result(status)
    except KeyboardInterrupt:
        with _sigint_ignored():
            if state["done"] > state["saved"]:
                save()
            compiles.join()
            write_log("interrupted")
        raise TrainingInterrupted(f"interrupted; {d} holds iteration {state['saved']} of {total} (continue with: "
                                  f"jaxaero train --resume {d})") from None
    except BaseException:
        with _sigint_ignored():
            compiles.join()
            with contextlib.suppress(Exception):
                write_log("failed")
        raise
    finally:
        compiles.join()
