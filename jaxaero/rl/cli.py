"""``jaxaero train`` and ``jaxaero eval``: PPO on the Chapter 6 quadrotor from the command line.

``jaxaero train --reward {ra,rb,rc} --preset PRESET --seed N --out DIR``
    trains a new run in DIR (:func:`jaxaero.rl.training.train`: chunks of ``--checkpoint-every``
    iterations, an exact checkpoint after each, a tqdm bar with V_avg and env steps/s). DIR must be
    new or empty; ``--force`` replaces a run already there. ``--resume DIR`` continues a run (in
    place, or copied to ``--out``); the result equals the uninterrupted run bit for bit on the CPU.
    ``--hover-check`` runs the hover test on every checkpoint and records the wall time until one
    passes (``time_to_hover_s`` in ``train_log.json``) and until one passes the tight hover
    (``time_to_tight_hover_s``: median final error under 5 cm, :func:`jaxaero.rl.tasks.tight_hover`);
    ``--stop-on-hover`` ends the run at the hover test's pass.
    Ctrl-C saves the last chunk and the log and exits with status 130; resume with ``--resume DIR``.
``jaxaero eval DIR``
    hover test, figure-8 against the PD (6.29), training curves: figures and ``eval.json`` in DIR.

Example::

    jaxaero train --preset fast --reward rc --seed 0 --out runs/rc0 --hover-check --stop-on-hover
    jaxaero eval runs/rc0
"""

from __future__ import annotations

import argparse
import json
import pathlib
from collections.abc import Iterator
from typing import Any

__all__ = ["register", "train_main", "eval_main", "seed_arg"]


def seed_arg(text: str) -> int:
    """argparse ``type`` of ``--seed``: an integer in [0, 2**64 - 1] (all of it is used; see
    :func:`jaxaero.rl.training.seed_key`)."""
    hi = 2**64 - 1
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {hi}] (0 .. 2**64 - 1), got {text!r}") from None
    if not 0 <= v <= hi:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {hi}] (0 .. 2**64 - 1), got {v}")
    return v


seed_arg.__name__ = "seed"


class _Presets:
    """``--preset``'s choices: :data:`jaxaero.rl.ppo.PRESETS` (a new preset appears by itself), imported only
    when argparse looks at them, so building the ``jaxaero`` parser (e.g. for ``jaxaero demo``) does not
    import the RL stack."""

    def _names(self) -> tuple[str, ...]:
        from jaxaero.rl.ppo import PRESETS  # noqa: PLC0415

        return tuple(PRESETS)

    def __iter__(self) -> Iterator[str]:
        return iter(self._names())

    def __contains__(self, name: object) -> bool:
        return name in self._names()

    def __len__(self) -> int:
        return len(self._names())


def register(subparsers: Any) -> None:
    from jaxaero.cli import float_in, int_at_least  # noqa: PLC0415

    p = subparsers.add_parser(
        "train",
        help="train a PPO hover policy for the Chapter 6 quadrotor",
        description=__doc__.split("\n\n")[1].split("``jaxaero eval")[0].strip(),
        epilog="example: jaxaero train --preset fast --reward rc --seed 0 --out runs/rc0 --hover-check --stop-on-hover",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--reward", choices=["ra", "rb", "rc"], default="rc")
    p.add_argument(
        "--preset",
        choices=_Presets(),
        default="fast",
        metavar="PRESET",
        help="PPO configuration (jaxaero.rl.ppo.preset): %(choices)s (default %(default)s)",
    )
    p.add_argument("--seed", type=seed_arg, default=0, help="integer in [0, 2**64 - 1] (default 0)")
    p.add_argument(
        "--out",
        type=str,
        default=None,
        help="run directory (default runs/<preset>_<reward>_<seed>; with --resume, the run's own)",
    )
    p.add_argument("--resume", type=str, default=None, help="continue the run in this directory")
    p.add_argument("--force", action="store_true", help="replace a run already in --out")
    p.add_argument(
        "--iterations",
        type=int_at_least(1),
        default=None,
        help="the run's total iterations (default the preset's; with --resume, extends the run)",
    )
    p.add_argument(
        "--checkpoint-every", type=int_at_least(1), default=None, help="iterations per chunk/checkpoint (new runs)"
    )
    p.add_argument(
        "--stop-after", type=int_at_least(0), default=None, help="stop (resumable) once this many iterations are done"
    )
    p.add_argument("--hover-check", action="store_true", help="run the hover test at every checkpoint")
    p.add_argument(
        "--hover-threshold",
        type=float_in(0.0, 1.0, lo_open=True),
        default=0.95,
        help="success rate of the hover test that counts as passing (default 0.95)",
    )
    p.add_argument("--stop-on-hover", action="store_true", help="stop when a checkpoint passes the hover test")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=train_main)

    e = subparsers.add_parser(
        "eval",
        help="evaluate a trained run: hover test, figure-8 vs PD, curves",
        epilog="example: jaxaero eval runs/rc0 --hover-n 100",
    )
    e.add_argument("run_dir")
    e.add_argument("--no-figures", action="store_true")
    e.add_argument("--hover-n", type=int_at_least(1), default=None, help="hover-test initial states (default 100)")
    e.set_defaults(func=eval_main)


class _TqdmProgress:
    """The :data:`jaxaero.rl.training.ProgressFn` of :func:`tqdm_progress`."""

    def __init__(self, disable: bool) -> None:
        self.disable = disable
        self.bar: Any = None
        self.at = 0
        self.post: dict[str, str] = {}

    def __call__(self, iteration: int, metrics: dict[str, Any]) -> None:
        from tqdm.auto import tqdm  # noqa: PLC0415

        if self.bar is None:
            self.bar = tqdm(
                total=metrics["num_iterations"], initial=iteration, unit="it", disable=self.disable, dynamic_ncols=True
            )
            self.at = iteration
        self.bar.update(iteration - self.at)
        self.at = iteration
        if "v_avg" in metrics:
            self.post.update(V_avg=f"{metrics['v_avg']:.1f}", steps_s=f"{metrics['env_steps_per_s']:.3g}")
        if "hover_success_rate" in metrics:
            self.post["hover"] = f"{metrics['hover_success_rate']:.2f}"
        self.bar.set_postfix(self.post)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def tqdm_progress(disable: bool = False) -> _TqdmProgress:
    """A :data:`jaxaero.rl.training.ProgressFn` drawing a tqdm bar (V_avg, env steps/s, last hover rate);
    ``.close()`` ends the bar."""
    return _TqdmProgress(disable)


def train_main(args: argparse.Namespace) -> int:
    import jax  # noqa: PLC0415

    from jaxaero.rl import ppo, training  # noqa: PLC0415

    cfg: Any = jax.config  # its flags are attributes that the stub does not declare
    if cfg.jax_compilation_cache_dir and cfg.jax_persistent_cache_min_compile_time_secs == 1.0:
        # with a cache, cache every program (by default those compiling in < 1 s, e.g. the hover check, are not)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    run = dict(
        num_iterations=args.iterations,
        checkpoint_every=args.checkpoint_every,
        stop_after=args.stop_after,
        hover_check=args.hover_check,
        hover_threshold=args.hover_threshold,
        stop_on_hover=args.stop_on_hover,
        force=args.force,
    )
    progress = tqdm_progress(disable=args.no_progress)
    try:
        if args.resume:
            log = training.train(args.out or args.resume, resume=args.resume, progress_fn=progress, **run)
        else:
            config = ppo.preset(args.preset, args.reward)
            out = pathlib.Path(args.out or f"runs/{args.preset}_{args.reward}_{args.seed}")
            log = training.train(
                out,
                config,
                seed=args.seed,
                labels={"preset": args.preset, "reward": args.reward},
                progress_fn=progress,
                **run,
            )
    finally:
        progress.close()
    print(json.dumps(log))
    return 0


def eval_main(args: argparse.Namespace) -> int:
    from jaxaero.rl import evaluate  # noqa: PLC0415

    summary = evaluate.evaluate_run(args.run_dir, figures=not args.no_figures, hover_n=args.hover_n)
    print(json.dumps(summary, indent=2))
    return 0
