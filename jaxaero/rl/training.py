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
import gc
import os
import pathlib
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import types

    import jax

    from jaxaero.rl.ppo import PPOConfig, RunnerState

from jaxaero import io
from jaxaero.rl import checkpoint as ck
from jaxaero.rl.envs import EnvConfig

__all__ = [
    "train",
    "seed_key",
    "check_seed",
    "default_checkpoint_every",
    "TrainingInterrupted",
    "SEED_LIMIT",
    "ProgressFn",
]

#: seeds are integers in ``[0, SEED_LIMIT)``: both 32-bit halves go into the PRNG key (:func:`seed_key`)
SEED_LIMIT = 2**64

#: ``progress_fn(iteration, metrics)``: ``metrics`` always holds ``num_iterations`` (the run's total);
#: after a chunk also ``v_avg``, ``env_steps_per_s`` and ``chunk_iterations``; after a hover check
#: ``hover_success_rate``. Called once before the first compilation with the iteration resumed from.
ProgressFn = Callable[[int, dict[str, Any]], None]

# iterations per chunk (and hover check) by preset when none is given: gpu chunks are short enough for
# frequent checks and long enough to amortise a chunk's launch
_PRESET_CHECKPOINT_EVERY = {"gpu": 10}


class TrainingInterrupted(KeyboardInterrupt):
    """Training was interrupted (SIGINT); the message says what the run directory holds and how to go on.
    A ``KeyboardInterrupt``, so code that handles Ctrl-C keeps doing so."""


def check_seed(seed: Any) -> int:
    """``seed`` as an ``int`` in ``[0, SEED_LIMIT)``, else ``ValueError`` naming the allowed range."""
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < SEED_LIMIT:
        raise ValueError(
            f"seed = {seed!r} is invalid: must be an integer in [0, 2**64 - 1] (0 <= seed <= {SEED_LIMIT - 1})"
        )
    return seed


def seed_key(seed: int) -> jax.Array:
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
    cfg: Any = jax.config  # its flags are attributes that the stub does not declare
    if cfg.jax_default_prng_impl == "threefry2x32":
        return jnp.array([hi, lo], dtype=jnp.uint32)
    key = jax.random.PRNGKey(lo)
    return jax.random.fold_in(key, hi) if hi else key


def default_checkpoint_every(config: PPOConfig, preset: str | None = None) -> int:
    """Iterations per chunk when none is given: 10 for the gpu preset, else a tenth of the run (1..20)."""
    if preset in _PRESET_CHECKPOINT_EVERY:
        return _PRESET_CHECKPOINT_EVERY[preset]
    return max(1, min(20, config.num_iterations // 10 or 1))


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
def _own(
    path: pathlib.Path, *, new: bool, force: bool = False, populate: Callable[[pathlib.Path], None] | None = None
) -> Iterator[pathlib.Path]:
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
        if populate is None:
            raise ValueError("a new run directory needs populate (what fills it)")
        if not held:
            populate(path)
            yield path
            return
        if not force:
            what = "a run" if any(n in held for n in (ck.CONFIG, ck.CKPT, ck.LOG)) else f"files ({', '.join(held[:5])})"
            raise FileExistsError(
                f"{path} already holds {what}; continue it with --resume {path}, replace it with "
                "--force, or choose another output directory"
            )
        if not any(n in held for n in (ck.CONFIG, ck.CKPT, ck.LOG)):
            raise FileExistsError(
                f"{path} is not empty and holds no jaxaero run ({', '.join(held[:5])}); --force "
                "only replaces run directories: choose another output directory"
            )
        # the new run is built beside the old one and swapped in, so the path always names a whole run
        tmp = pathlib.Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".new.tmp"))
        try:
            with io.directory_lock(tmp):  # its lock file moves with it: the new run is locked from the start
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
        box: dict[str, Any] = {}

        def work() -> None:
            try:
                box["v"] = make()
                if done is not None:
                    done()
            except BaseException as e:  # noqa: BLE001  (re-raised by get())
                box["e"] = e

        th = threading.Thread(target=work, name="jaxaero-compile")
        th.start()
        self.threads.append(th)

        def get() -> Any:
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


class _Interrupts:
    """Ctrl-C while training: SIGINT raises ``KeyboardInterrupt`` at once (out of a wait for a compilation too),
    except inside a garbage-collector callback (jax frees XLA buffers in one), where Python would print the
    exception and drop it: there it is kept and raised by the next :meth:`check`, between chunks."""

    def __init__(self) -> None:
        self.pending = False
        self.old: Callable[[int, types.FrameType | None], Any] | int | None = None

    def __enter__(self) -> _Interrupts:
        if threading.current_thread() is threading.main_thread():
            self.old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: OSError) -> None:
        if self.old is not None:
            signal.signal(signal.SIGINT, self.old)

    def _handler(self, signum: int, frame: types.FrameType | None) -> None:
        self.pending = True
        codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
        f = frame
        while f is not None:
            if f.f_code in codes:
                return
            f = f.f_back
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.pending:
            raise KeyboardInterrupt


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


def _read_log(path: pathlib.Path, info: dict[str, Any], done: int) -> dict[str, Any]:
    """The run's earlier log (its hover checks up to the checkpoint's iteration ``done``), or a new one."""
    fresh: dict[str, Any] = {
        "run_id": info.get("run_id"),
        "time_to_hover_s": None,
        "time_to_tight_hover_s": None,
        "hover_checks": [],
        "segments": [],
    }
    if not path.exists():
        return fresh
    advice = "delete it to resume without the earlier hover checks"
    log = io.read_json(path, "training log", advice)
    if not isinstance(log, dict) or not isinstance(log.get("hover_checks", []), list):
        raise io.DamagedFileError(path, "not a jaxaero training log", advice)
    if log.get("run_id") != info.get("run_id"):
        raise io.DamagedFileError(
            path, f"belongs to another run (run_id {log.get('run_id')!r}, {ck.CONFIG}'s {info.get('run_id')!r})", advice
        )
    log = {**fresh, **log}
    log["hover_checks"] = [c for c in log["hover_checks"] if c.get("iteration", 0) <= done]
    if log.get("hover_iteration") is not None and log["hover_iteration"] > done:
        for k in ("time_to_hover_s", "hover_unix_s", "time_to_hover_cpu_s", "hover_iteration"):
            log[k] = None
    if log.get("tight_hover_iteration") is not None and log["tight_hover_iteration"] > done:
        for k in ("time_to_tight_hover_s", "tight_hover_unix_s", "time_to_tight_hover_cpu_s", "tight_hover_iteration"):
            log[k] = None
    if not log["segments"] and "wall_s" in log:  # a log written before segments existed: one earlier segment
        log["segments"] = [{"wall_s": log["wall_s"], "cpu_s": log.get("cpu_s", 0.0), "iterations": done}]
    return log


# ----------------------------------------------------------------------------------------------
# train


def _validate(
    config: PPOConfig | None,
    resume: os.PathLike | str | None,
    seed: int,
    num_iterations: int | None,
    checkpoint_every: int | None,
    stop_after: int | None,
    hover_threshold: float,
) -> None:
    if (config is None) == (resume is None):
        raise ValueError("train needs either config (a new run) or resume (a run directory to continue), not both")
    if config is not None:
        check_seed(seed)
    for name, v, lo in (
        ("num_iterations", num_iterations, 1),
        ("checkpoint_every", checkpoint_every, 1),
        ("stop_after", stop_after, 0),
    ):
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < lo):
            raise ValueError(f"{name} = {v!r} is invalid: must be an integer >= {lo}")
    if not 0.0 < hover_threshold <= 1.0:
        raise ValueError(f"hover_threshold = {hover_threshold!r} is invalid: must be in (0, 1]")


def train(
    run_dir: os.PathLike | str,
    config: PPOConfig | None = None,
    *,
    seed: int = 0,
    resume: os.PathLike | str | None = None,
    force: bool = False,
    labels: dict[str, Any] | None = None,
    num_iterations: int | None = None,
    checkpoint_every: int | None = None,
    stop_after: int | None = None,
    hover_check: bool = False,
    hover_threshold: float = 0.95,
    stop_on_hover: bool = False,
    stop_on: str = "hover",
    progress_fn: ProgressFn | None = None,
) -> dict[str, Any]:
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
      hover_check: run the hover test (:func:`jaxaero.rl.evaluate.make_hover_check`) on every checkpoint;
        the first whose success rate is ``>= hover_threshold`` sets ``time_to_hover_s``, the first that
        passes the tight hover (:func:`jaxaero.rl.tasks.tight_hover`) sets ``time_to_tight_hover_s``
        (each check's record holds its tight-hover figures under ``tight``);
        ``stop_on_hover`` ends the run at the first pass of ``stop_on``: ``"hover"`` (the hover test)
        or ``"tight"`` (the tight hover).
      progress_fn: ``progress_fn(iteration, metrics)`` (:data:`ProgressFn`).

    Returns the log (``train_log.json``'s content) with ``run_dir`` and ``status``. Raises ``ValueError``
    for bad arguments before anything is written, :class:`jaxaero.io.DamagedFileError` for a damaged or
    foreign file, ``FileExistsError``/``PermissionError`` for a directory that cannot be used,
    :class:`jaxaero.io.DirectoryInUseError` while another process trains in it, and
    :class:`TrainingInterrupted` on Ctrl-C (after saving).
    """
    _validate(config, resume, seed, num_iterations, checkpoint_every, stop_after, hover_threshold)
    if stop_on not in ("hover", "tight"):
        raise ValueError(f"stop_on = {stop_on!r} is invalid: must be 'hover' or 'tight'")
    if hover_check and config is not None and not isinstance(config.env, EnvConfig):
        raise ValueError(
            "hover_check is invalid for this preset: the hover test flies the (6.23) hover "
            "environment's policies, not those of the authors' environment"
        )
    run_dir = pathlib.Path(run_dir)
    owner: contextlib.AbstractContextManager[pathlib.Path]
    if config is not None:
        every = checkpoint_every or default_checkpoint_every(config, (labels or {}).get("preset"))
        if num_iterations is not None:
            config = dataclasses.replace(config, num_iterations=num_iterations)
        info = ck.new_run_info(config, seed, every, **(labels or {}))
        owner = _own(run_dir, new=True, force=force, populate=lambda d: ck.write_json_atomic(d / ck.CONFIG, info))
    else:
        assert resume is not None  # _validate: a config or a run to resume
        owner = _resumed_owner(run_dir, pathlib.Path(resume), force)
    with owner as d:
        return _train_owned(
            d,
            resumed=config is None,
            num_iterations=num_iterations,
            checkpoint_every=checkpoint_every,
            stop_after=stop_after,
            hover_check=hover_check,
            hover_threshold=hover_threshold,
            stop_on_hover=stop_on_hover,
            stop_on=stop_on,
            progress_fn=progress_fn,
        )


def _resumed_owner(
    run_dir: pathlib.Path, src: pathlib.Path, force: bool
) -> contextlib.AbstractContextManager[pathlib.Path]:
    """The lock on ``run_dir`` for continuing the run in ``src``: in place, or on a copy of its files made
    under the lock (a damaged source fails before anything is copied)."""
    if src.exists() and run_dir.exists() and src.samefile(run_dir):
        return _own(run_dir, new=False)
    if not (src / ck.CONFIG).is_file():
        raise FileNotFoundError(f"{src} is not a jaxaero run directory (no {ck.CONFIG})")
    ck.read_run_info(src)

    def populate(d: pathlib.Path) -> None:
        for name in (ck.CONFIG, ck.CKPT, ck.LOG):
            if (src / name).exists():
                io.write_bytes(d / name, (src / name).read_bytes())

    return _own(run_dir, new=True, force=force, populate=populate)


def _train_owned(
    d: pathlib.Path,
    *,
    resumed: bool,
    num_iterations: int | None,
    checkpoint_every: int | None,
    stop_after: int | None,
    **run: Any,
) -> dict[str, Any]:
    """:func:`train` in the directory ``d``, whose lock this process holds and whose config.json is written."""
    import numpy as np  # noqa: PLC0415

    config, info = ck.read_run_info(d)
    every = info["checkpoint_every"]
    if resumed and checkpoint_every is not None and checkpoint_every != every:
        raise ValueError(
            f"checkpoint_every = {checkpoint_every} is invalid for this run: its chunks are {every} "
            "iterations (fixed when it started, so that a resumed run equals an uninterrupted one)"
        )
    s = _Session(d, config, info)
    restored = ck.read_checkpoint(d, config, info, template=s.rs_shape)
    if restored is not None:
        s.rs, s.history = restored[0], {k: np.asarray(v).tolist() for k, v in restored[1].items()}
        s.done = s.saved = int(s.rs.iteration)
    if num_iterations is not None and num_iterations != config.num_iterations:
        if num_iterations < s.done:
            raise ValueError(f"num_iterations = {num_iterations} is invalid: the run has done {s.done} iterations")
        s.config = config = dataclasses.replace(config, num_iterations=num_iterations)
        s.info = info = {**info, "config": {**info["config"], "num_iterations": num_iterations}}
        ck.write_json_atomic(d / ck.CONFIG, info)  # the hash leaves num_iterations out: the identity stays
    s.log = _read_log(d / ck.LOG, info, s.done)
    total = config.num_iterations
    stop_at = total if stop_after is None else min(total, stop_after)
    passed_key = "time_to_tight_hover_s" if run["stop_on"] == "tight" else "time_to_hover_s"
    hovered = run["stop_on_hover"] and s.log.get(passed_key) is not None
    if s.done >= stop_at or hovered:  # nothing to train: nothing is compiled or written
        return s.result("finished" if s.done >= total else "hover" if hovered else "stopped")
    with _Interrupts() as interrupts:
        return s.run(stop_at, interrupts, **run)


class _Session:
    """One process's training of a run directory (a segment of its log): state, log, checkpoints, the loop."""

    def __init__(self, d: pathlib.Path, config: PPOConfig, info: dict[str, Any]) -> None:
        import jax  # noqa: PLC0415

        from jaxaero.rl import ppo  # noqa: PLC0415

        self.t_start, self.c_start, self.u_start = time.perf_counter(), time.process_time(), time.time()
        self.d, self.config, self.info, self.every = d, config, info, info["checkpoint_every"]
        self.timing: dict[str, float] = {}
        self.backend = jax.default_backend()
        self.fns = ppo.make_train(config)
        self.key = seed_key(info["seed"])
        self.rs_shape = jax.eval_shape(self.fns.init, self.key)
        self.rs: RunnerState | None = None
        self.history: dict[str, list[Any]] = {}
        self.done = self.saved = 0
        self.t_save = self.t_check = 0.0
        self.compiles = _Compiles()
        self.log: dict[str, Any] = {}

    def mark(self, name: str) -> None:
        self.timing.setdefault(name, round(time.perf_counter() - self.t_start, 4))

    def result(self, status: str) -> dict[str, Any]:
        return {"run_dir": str(self.d), **self.log, "status": status}

    def chunk(self, k: int) -> int:
        """Iterations of the chunk starting at ``k``: chunks end at multiples of ``every`` (or the end)."""
        return min(self.every - k % self.every, self.config.num_iterations - k)

    def begin(self) -> None:
        """Open this process's segment in the log."""
        self.prior_wall = sum(s.get("wall_s", 0.0) for s in self.log["segments"])
        self.prior_cpu = sum(s.get("cpu_s", 0.0) for s in self.log["segments"])
        self.seg = {
            "start_unix_s": self.u_start,
            "start_iteration": self.done,
            "iterations": self.done,
            "backend": self.backend,
            "status": "running",
            "timing": self.timing,
        }
        self.log["segments"].append(self.seg)
        self.log.setdefault("start_unix_s", self.u_start)
        self.log.update(backend=self.backend, checkpoint_every=self.every)

    def clocks(self) -> tuple[float, float]:
        """Training wall and CPU time of the run so far (all segments) [s]."""
        return (
            self.prior_wall + time.perf_counter() - self.t_start,
            self.prior_cpu + time.process_time() - self.c_start,
        )

    def write_log(self, status: str) -> None:
        c, it = self.config, self.saved
        self.timing.update(hover_checks_s=round(self.t_check, 4), checkpoint_saves_s=round(self.t_save, 4))
        wall, cpu = self.clocks()
        self.seg.update(iterations=it, wall_s=wall - self.prior_wall, cpu_s=cpu - self.prior_cpu, status=status)
        self.log.update(
            iterations=it,
            env_steps=it * c.steps_per_iteration,
            agent_steps=it * c.num_envs * c.num_steps,
            wall_s=wall,
            cpu_s=cpu,
            timing=self.timing,
            status=status,
        )
        ck.write_json_atomic(self.d / ck.LOG, self.log)

    def save(self) -> None:
        import numpy as np  # noqa: PLC0415

        t = time.perf_counter()
        rs, hist, done = self.latest
        ck.save(
            self.d,
            rs,
            {k: np.asarray(v) for k, v in hist.items()},
            {
                "iteration": done,
                "seed": self.info["seed"],
                "checkpoint_every": self.every,
                "run_id": self.info.get("run_id"),
                "config_hash": self.info.get("config_hash"),
            },
        )
        self.saved = done
        self.t_save += time.perf_counter() - t

    def hover(self, exe: Callable[[], Any], threshold: float) -> tuple[float, bool, bool]:
        """Run the hover check on the latest checkpoint; ``(rate, first hover pass, first tight pass)``."""
        from jaxaero.rl import evaluate  # noqa: PLC0415

        assert self.rs is not None  # a chunk has run
        t = time.perf_counter()
        res = exe()(self.rs.params)
        rate = float(res["success_rate"])
        tight = evaluate.summarize_tight_hover(res)
        self.t_check += time.perf_counter() - t
        wall, cpu = self.clocks()
        self.log["hover_checks"].append(
            {
                "iteration": self.done,
                "success_rate": rate,
                "tight": tight,
                "wall_s": wall,
                "cpu_s": cpu,
                "check_s": time.perf_counter() - t,
                "unix_s": time.time(),
            }
        )
        first = rate >= threshold and self.log["time_to_hover_s"] is None
        if first:
            self.log.update(
                time_to_hover_s=wall, hover_unix_s=time.time(), time_to_hover_cpu_s=cpu, hover_iteration=self.done
            )
        first_tight = tight["passed"] and self.log.get("time_to_tight_hover_s") is None
        if first_tight:
            self.log.update(
                time_to_tight_hover_s=wall,
                tight_hover_unix_s=time.time(),
                time_to_tight_hover_cpu_s=cpu,
                tight_hover_iteration=self.done,
            )
        return rate, first, first_tight

    def compile_first(self, hover_check: bool) -> tuple[dict[int, Callable[[], Any]], Callable[[], Any] | None]:
        """Lower the first chunk here, then compile it, the hover check and ``init`` side by side (tracing holds
        the GIL; XLA's compilation does not). Returns ``(executables by chunk length, hover executable)``."""
        import jax  # noqa: PLC0415

        self.run_jit = jax.jit(self.fns.run, static_argnums=1)
        n = self.chunk(self.done)
        low = self.run_jit.lower(self.rs_shape, n)
        self.mark("lower_first_chunk_s")
        exes = {n: self.compiles.start(low.compile, lambda: self.mark("compile_first_chunk_s"))}
        hover_exe = None
        if hover_check:
            from jaxaero.rl import evaluate  # noqa: PLC0415

            env, params = self.config.env, self.rs_shape.params
            if not isinstance(env, EnvConfig):
                raise ValueError(
                    "hover_check is invalid for this run: the hover test flies the (6.23) hover "
                    "environment's policies, not those of the authors' environment"
                )
            hover_exe = self.compiles.start(
                lambda: evaluate.make_hover_check(env).lower(params).compile(),
                lambda: self.mark("compile_hover_check_s"),
            )
        self.write_log("running")  # on record: the compilations have started
        if self.rs is None:
            self.rs = jax.block_until_ready(jax.jit(self.fns.init)(self.key))
        self.mark("init_s")
        return exes, hover_exe

    def step(self, exes: dict[int, Callable[[], Any]]) -> tuple[int, dict[str, Any], float]:
        """Train one chunk; ``(iterations, metrics, seconds)``."""
        import jax  # noqa: PLC0415
        import numpy as np  # noqa: PLC0415

        n = self.chunk(self.done)
        if n not in exes:
            exes[n] = self.compiles.start(self.run_jit.lower(self.rs_shape, n).compile)
        t = time.perf_counter()
        rs, m = exes[n]()(self.rs)
        m = jax.device_get(m)
        hist = {**self.history}
        for k, v in m.items():
            hist[k] = hist.get(k, []) + np.asarray(v).tolist()
        self.latest = (rs, hist, int(rs.iteration))  # one assignment: a Ctrl-C sees the old or the new chunk
        self.rs, self.history, self.done = self.latest
        self.mark("first_chunk_done_s")
        return n, m, time.perf_counter() - t

    def run(
        self,
        stop_at: int,
        interrupts: _Interrupts,
        *,
        hover_check: bool,
        hover_threshold: float,
        stop_on_hover: bool,
        stop_on: str,
        progress_fn: ProgressFn | None,
    ) -> dict[str, Any]:
        total = self.config.num_iterations
        self.begin()
        self.latest = (self.rs, self.history, self.done)
        report = progress_fn or (lambda it, m: None)
        try:
            self.write_log("running")  # the segment is on record before the first compile
            report(self.done, {"num_iterations": total})
            exes, hover_exe = self.compile_first(hover_check)
            stop = False
            while self.done < stop_at and not stop:
                interrupts.check()
                n, m, dt = self.step(exes)
                self.save()
                report(
                    self.done,
                    {
                        "num_iterations": total,
                        "v_avg": float(m["v_avg"][-1]),
                        "chunk_iterations": n,
                        "env_steps_per_s": n * self.config.steps_per_iteration / max(dt, 1e-9),
                    },
                )
                if hover_exe is not None:
                    rate, first, first_tight = self.hover(hover_exe, hover_threshold)
                    stop = (first_tight if stop_on == "tight" else first) and stop_on_hover
                    report(self.done, {"num_iterations": total, "hover_success_rate": rate})
                self.write_log("running")
            interrupts.check()
            status = "hover" if stop else "finished" if self.done >= total else "stopped"
            self.compiles.join()
            self.write_log(status)
            return self.result(status)
        except KeyboardInterrupt:
            with _sigint_ignored():
                if self.latest[2] > self.saved:
                    self.save()
                self.compiles.join()
                self.write_log("interrupted")
            raise TrainingInterrupted(
                f"{self.d} holds iteration {self.saved} of {total} (continue with: jaxaero train --resume {self.d})"
            ) from None
        except BaseException:
            with _sigint_ignored():
                self.compiles.join()
                with contextlib.suppress(Exception):
                    self.write_log("failed")
            raise
        finally:
            self.compiles.join()
