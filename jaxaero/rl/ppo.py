"""PPO of Section 6.2 (Algorithm 1, Table 6.2), PureJaxRL style: ``make_train(config)`` -> pure ``train(key)``.

Everything runs under ``jit``: the rollout of ``num_envs`` environments for ``num_steps`` actions is
one ``lax.scan``; GAE (6.15)-(6.16) is a reverse ``lax.scan``; the actor (``actor_epochs`` = M) and
critic (``critic_epochs`` = B) updates are scans over epochs and minibatches; the iterations are a
scan too. So ``jax.jit(jax.vmap(train))(keys)`` trains many seeds at once, and
``jax.vmap(train)(keys, hparams)`` a hyperparameter grid (:class:`HParams` holds the vmappable
scalars: gamma, lambda, epsilon, alpha, beta, entropy coefficient).

Implemented forms (and where they differ from the printed thesis):

* Actor objective: the clipped surrogate (6.14) with the saturation (6.18),
  ``J = mean(min(k A, clip(k, 1 - eps, 1 + eps) A))``, ``k = pi_theta / pi_theta_old`` (6.17), averaged
  over the batch as in line 9 of Algorithm 1. Optionally advantages are normalised per minibatch
  (standard PPO practice, ``normalize_adv``; off in the ``thesis`` preset).
* Advantages: GAE ``A_t = sum_l (gamma lambda)^l delta_{t+l}`` (6.15), ``delta_t = r_{t+1} +
  gamma v(s_{t+1}) - v(s_t)`` (6.16), where the sum and the bootstrap stop at episode ends:
  at a *termination* (leaving the flight volume) ``v(s_{t+1}) = 0``; at a *truncation* (episode
  length T reached) the value of the true final state is bootstrapped, ``delta_t = r + gamma
  v(s_T) - v(s_t)``, since the task is continuing (Section 6.2.2) and T only limits the data.
* Critic loss: ``critic_target="td0"`` is (6.21) literally, the one-step error
  ``(r + gamma (1 - term) v(s') - v(s))^2`` with the target recomputed from the current critic at
  every gradient step (semi-gradient: no gradient through the target); ``"gae"`` regresses on the
  lambda-returns ``A + v_old`` (the usual PPO critic, faster; the ``fast`` preset).
* Separate optax Adam optimisers with step sizes alpha (actor) and beta (critic) as in (6.20),
  (6.22), optional global-norm clipping.
* Policy: Gaussian (6.10) with fixed (``learn_sigma=False``) or learned log sigma.
* Spinning Up's PPO (the ``authors`` preset): ``target_kl`` stops the policy steps of an iteration at
  the first step whose approximate KL ``mean(log pi_old - log pi)`` (evaluated before the step, on the
  whole batch) exceeds ``1.5 target_kl`` (a ``lax.while_loop``: traceable and vmappable; under ``vmap``
  a run that has stopped keeps its parameters while the others go on); ``critic_target="rtg"``
  regresses the critic on the discounted rewards-to-go, bootstrapped with ``v(s')`` at truncations and
  at the end of the rollout; ``reset_every_iteration`` starts every iteration from fresh episodes
  (Spinning Up resets at the end of each epoch), so the episode cut there is neither logged nor a
  termination; advantages are normalised over the whole batch (``normalize_adv`` with one minibatch).

``V_avg`` (Figs. 6.5, 6.6) is logged as ``metrics["v_avg"]``: the mean return of the episodes that
ended during the iteration (the last value is carried when none ended).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import optax
from jax.typing import ArrayLike, DTypeLike

from jaxaero.rl import networks as nets
from jaxaero.rl.losses import clipped_surrogate, compute_gae, compute_rewards_to_go
from jaxaero.rl.envs import AuthorsEnvConfig, AuthorsHoverEnv, EnvConfig, QuadrotorEnv

__all__ = [
    "PPOConfig",
    "HParams",
    "preset",
    "make_train",
    "compute_gae",
    "compute_rewards_to_go",
    "clipped_surrogate",
    "make_env",
    "PRESETS",
    "Transition",
    "RunnerState",
    "Trainer",
    "actor_lr_factor",
]


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """Static PPO configuration (hashable). Lengths count agent steps unless noted.

    Attributes:
      env: :class:`jaxaero.rl.envs.EnvConfig` (reward, action_repeat, episode length, ...).
      num_envs, num_steps: parallel environments and actions per environment per iteration
        (K = num_envs * num_steps transitions per iteration).
      num_iterations: PPO iterations (the outer loop of Algorithm 1).
      actor_epochs, critic_epochs: M and B of Algorithm 1 (passes over the batch).
      num_minibatches: minibatches per pass (1 = full-batch gradient steps as in Algorithm 1).
      hidden: N, the width of both hidden layers.
      gamma, gae_lambda, clip_eps, lr_actor, lr_critic, ent_coef: defaults of :class:`HParams`.
      max_grad_norm: global-norm gradient clip (None: off).
      normalize_adv: normalise advantages per minibatch.
      critic_target: ``"td0"`` ((6.21)), ``"gae"`` (lambda-returns) or ``"rtg"`` (discounted
        rewards-to-go, Spinning Up).
      learn_sigma, log_std_init: the policy's standard deviation ``sigma = exp(log_std)``.
      obs_scale: optional fixed (12,) divisor of the network input.
      reward_scale: the learner sees ``reward_scale * r`` (logged returns are unscaled).
      desync_episodes: start env i ``U{0..T-1}`` actions into its first episode (the first
        episodes are shorter; afterwards the envs' episode phases stay spread out).
      target_kl: stop the actor steps of an iteration once the approximate KL exceeds
        ``1.5 target_kl`` (None: always ``actor_epochs`` x ``num_minibatches`` steps).
      reset_every_iteration: reset every environment at the start of each iteration (Spinning Up's
        epochs); needs ``desync_episodes=False``.
      rollout_unroll: unroll factor of the rollout's ``lax.scan`` (fewer loop trips on an accelerator).
      joint_epochs: run the actor and critic updates in one scan (one forward/backward pass per
        minibatch over both networks, each still with its own Adam and step size; needs
        ``actor_epochs == critic_epochs``). Same algorithm as two scans when the critic loss does
        not depend on the actor (it does not), but half the compiled code and kernel launches.
        Kept as the ``gpu`` preset's setting (6/6 seeds hover there, median 250 iterations;
        docs/results/rl.md 6.1f), not a default: it needs equal epoch counts.
      init: ``"lecun"`` (the default: brax's lecun-uniform; no QR, so it compiles about 2 s faster
        on the CPU than the orthogonal init, and the hovering presets use it), ``"orthogonal"``
        (PureJaxRL/CleanRL; the ``thesis`` preset, as its documented runs) or ``"torch"`` (PyTorch's
        ``nn.Linear`` default, the authors' Spinning Up networks; :func:`jaxaero.rl.networks.init_mlp`).
      flat_optimizer: run each network's gradient clip and Adam on one flat vector of its parameters
        (``optax.flatten``) instead of leaf by leaf. The same algorithm (Adam is elementwise, the
        global norm is the same sum), rounded differently (the norm's sum is taken in another
        order), and one update kernel per network instead of one per leaf: fewer fusions to
        compile and to launch per gradient step. Off by default: on 12 seeds it hovered as often within
        the noise (9/12 against 11/12, same median; docs/results/rl.md 6.1g) and compiles about a
        sixth faster; ``jaxaero train --optimizer flat`` turns it on.
      anneal_start, anneal_final: from iteration ``anneal_start`` on, the actor's step size alpha falls
        linearly to ``anneal_final * alpha`` at ``num_iterations`` (:func:`actor_lr_factor`; None: a
        constant alpha, as in the thesis). Late policy steps then stop moving the hover point about.
    """

    env: EnvConfig | AuthorsEnvConfig = EnvConfig()
    num_envs: int = 4
    num_steps: int = 1000
    num_iterations: int = 4000
    actor_epochs: int = 80
    critic_epochs: int = 80
    num_minibatches: int = 1
    hidden: int = 64
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2
    lr_actor: float = 3e-4
    lr_critic: float = 1e-3
    ent_coef: float = 0.0
    max_grad_norm: float | None = None
    normalize_adv: bool = False
    critic_target: str = "td0"
    learn_sigma: bool = False
    log_std_init: float = -1.0
    obs_scale: tuple[float, ...] | None = None
    reward_scale: float = 1.0
    desync_episodes: bool = True
    target_kl: float | None = None
    reset_every_iteration: bool = False
    rollout_unroll: int = 1
    joint_epochs: bool = False
    init: str = "lecun"
    flat_optimizer: bool = False
    anneal_start: int | None = None
    anneal_final: float = 1.0

    def __post_init__(self) -> None:
        for name in (
            "num_envs",
            "num_steps",
            "num_iterations",
            "actor_epochs",
            "critic_epochs",
            "num_minibatches",
            "hidden",
        ):
            v = getattr(self, name)
            if int(v) != v or v < 1:
                raise ValueError(f"PPOConfig.{name} = {v} is invalid: must be an integer >= 1")
        if (self.num_envs * self.num_steps) % self.num_minibatches:
            raise ValueError(
                f"PPOConfig.num_minibatches = {self.num_minibatches} is invalid: must divide "
                f"num_envs * num_steps = {self.num_envs * self.num_steps}"
            )
        if self.joint_epochs and self.actor_epochs != self.critic_epochs:
            raise ValueError(
                f"PPOConfig.joint_epochs needs actor_epochs == critic_epochs, got "
                f"{self.actor_epochs} and {self.critic_epochs}"
            )
        if self.init not in nets.INITS:
            raise ValueError(f"PPOConfig.init = {self.init!r} is invalid: must be one of {nets.INITS}")
        if self.critic_target not in ("td0", "gae", "rtg"):
            raise ValueError(
                f"PPOConfig.critic_target = {self.critic_target!r} is invalid: must be 'td0', 'gae' or 'rtg'"
            )
        if self.target_kl is not None and not self.target_kl > 0:
            raise ValueError(f"PPOConfig.target_kl = {self.target_kl} is invalid: must be None or > 0")
        if self.target_kl is not None and self.joint_epochs:
            raise ValueError("PPOConfig.target_kl needs joint_epochs=False (the KL stop ends the actor's steps only)")
        if self.reset_every_iteration and self.desync_episodes:
            raise ValueError(
                "PPOConfig.reset_every_iteration needs desync_episodes=False (every iteration starts fresh episodes)"
            )
        if int(self.rollout_unroll) != self.rollout_unroll or self.rollout_unroll < 1:
            raise ValueError(f"PPOConfig.rollout_unroll = {self.rollout_unroll} is invalid: must be an integer >= 1")
        if not 0 < self.gamma <= 1 or not 0 <= self.gae_lambda <= 1:
            raise ValueError(
                f"PPOConfig.gamma = {self.gamma}, gae_lambda = {self.gae_lambda} are invalid: "
                "need 0 < gamma <= 1 and 0 <= gae_lambda <= 1"
            )
        if not self.clip_eps > 0:
            raise ValueError(f"PPOConfig.clip_eps = {self.clip_eps} is invalid: must be > 0")
        if self.anneal_start is not None and (int(self.anneal_start) != self.anneal_start or self.anneal_start < 0):
            raise ValueError(
                f"PPOConfig.anneal_start = {self.anneal_start} is invalid: must be None or an integer >= 0"
            )
        if not 0.0 <= self.anneal_final <= 1.0:
            raise ValueError(f"PPOConfig.anneal_final = {self.anneal_final} is invalid: must be in [0, 1]")

    @property
    def steps_per_iteration(self) -> int:
        """Physics steps (of (6.24)) per iteration."""
        return self.num_envs * self.num_steps * self.env.action_repeat

    def hparams(self, dtype: DTypeLike = jnp.float32) -> "HParams":
        return HParams(*(jnp.asarray(getattr(self, f), dtype) for f in HParams._fields))


class HParams(NamedTuple):
    """The vmappable hyperparameters (each a scalar array; batch them to vmap a grid)."""

    gamma: Any
    gae_lambda: Any
    clip_eps: Any
    lr_actor: Any
    lr_critic: Any
    ent_coef: Any


def preset(name: str, reward: str = "rc", **overrides: Any) -> PPOConfig:
    """``"thesis"`` (Table 6.2), ``"fast"`` (tuned for wall time on the 2-core CPU), ``"gpu"`` or ``"tiny"``.

    thesis: K = 4000 transitions per iteration (4 envs x 1000 steps, the policy acting every 1 ms),
      M = B = 80 full-batch Adam steps, gamma = 0.99, lambda = 0.95, eps = 0.2, alpha = 3e-4,
      beta = 1e-3, N = 64, T = 1000, fixed sigma = exp(-1), critic (6.21); 4000 iterations (16 M
      steps, the thesis's 15.5 M).
    fast: tuned for wall time on a 2-core CPU (time-to-hover; see docs/results/ch6.md): the policy
      acts every 40 ms (action_repeat = 40; gamma = 0.98 spans ~2 s, the time to fly from [1, 1, 0]
      to the origin), T = 3000-step (3 s, 75-decision) episodes, 64 envs x 16 steps with
      desynchronised episode phases, actor 4 epochs / critic 8 epochs of 4 minibatches of 256
      (alpha = 5e-4, beta = 3e-3: the critic must fit the large state dependence of r_b, r_c before
      the actor follows its advantages), lambda-return critic, normalised advantages, learned sigma
      from exp(-1.5), gradient clip 0.5, lecun init (the orthogonal init's QR costs seconds of
      compile), rewards scaled by 0.1 for the learner, network input divided by FAST_OBS_SCALE
      (angles x5, rates and velocities x2, positions /2: unit-size features). Small batches and
      many iterations: the update, not the simulation, is the CPU cost (about 15 ms/iteration).
      The tight hover (:func:`jaxaero.rl.tasks.tight_hover`: median final error under 5 cm) takes
      three more settings (on seeds 0-2, with only some of them or a weaker bonus most policies ended
      5 to 20 cm off, the hover point drifting from one check to the next): the hover bonus ``3 exp(-|p|^2 / 0.2^2)``
      (:class:`jaxaero.rl.envs.EnvConfig`), a pull towards the target where the cone ``-|p|`` is
      balanced by the motion terms; 3 s episodes rather than T = 1 s, so that the starts, spread over
      +-1.5 m, reach the target within an episode and the data holds the settled hover; and the actor's
      step size annealed linearly from iteration 200 to a tenth at 600 (:func:`actor_lr_factor`), so
      the late updates stop moving the hover point. The final policy is the mean action.
    gpu: the fast preset rearranged for an accelerator, where an iteration costs its *sequential*
      steps (rollout steps, each a loop of 40 physics steps, and gradient steps; every loop trip
      launches kernels), not its width: 128 envs x 8 steps (the same 1024 transitions per
      iteration as fast, in half the rollout steps), actor and critic updated together
      (``joint_epochs``: one forward/backward per minibatch over both networks, each with its own
      Adam) for 8 epochs of 4 minibatches of 256 = 32 sequential gradient steps per iteration
      (fast: 16 + 32 = 48), half the update code to compile. Everything else as fast. On the CPU
      (docs/results/ch6.md) it needs about as many iterations to the hover test as fast
      (seeds 0..5: 190, 70, >500, 310, 220, 400); wider batches (256-1024 envs, with the fast
      preset's or larger steps) needed as many or more iterations, so the gain on a GPU is the
      cheaper iteration, not fewer of them. The tight-hover settings of fast (hover bonus, 3 s episodes,
      step-size annealing) are not part of it: its numbers above were measured without them.
    tiny: a few-second smoke configuration for tests (4 envs, N = 16).
    authors: the protocol of the Chapter 6 training code (Spinning Up's PPO on RLSchool's quadrotor):
      :class:`jaxaero.rl.envs.AuthorsEnvConfig` (10 ms actions over 1 ms physics, 9 substeps per action as
      the training code ran them, 10 s = 1000-action episodes from rest at 5 m, the hover reward with
      the power, healthy and hover-band terms; ``env_plant="thesis"`` for (6.23) with [u, tau]
      actions), one environment x 4000 steps per iteration (epoch), a reset at each epoch, 80
      full-batch policy steps with the KL stop at 1.5 x 0.01 and 80 value steps on the
      rewards-to-go, advantages normalised over the epoch, alpha = 3e-4, beta = 4e-4, gamma = 0.99,
      lambda = 0.95, eps = 0.2, 64 x 64 tanh, state-independent learned log sigma from -0.5,
      PyTorch's default init, no gradient clip, unscaled rewards and observations; 4000 epochs.
    """
    env_over = {k[4:]: overrides.pop(k) for k in list(overrides) if k.startswith("env_")}
    if name not in PRESETS:
        raise ValueError(f"preset = {name!r} is invalid: must be one of {PRESETS}")
    if name == "gpu":  # the fast preset rearranged (see above), without its tight-hover settings
        env_over = {**_GPU_ENV, **env_over}
        fast = preset("fast", reward, **{f"env_{k}": v for k, v in env_over.items()})
        return dataclasses.replace(fast, **{**_GPU, **overrides})
    env_kind, env_fields, fields = _PRESET_FIELDS[name]
    env = env_kind(**{"reward": reward, **env_fields, **env_over})
    geometry = dict(zip(_GEOMETRY_FIELDS, _GEOMETRY[name]))
    return PPOConfig(env=env, **{**geometry, **fields, **overrides})


PRESETS = ("thesis", "fast", "gpu", "tiny", "authors")
GPU_ENVS, GPU_STEPS, GPU_EPOCHS = 128, 8, 8  # the gpu preset (see preset())
FAST_OBS_SCALE = (2.0, 2.0, 2.0, 0.2, 0.2, 0.2, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5)

# The presets of preset(), as replacements of PPOConfig's defaults (Table 6.2). The batch geometry of each
# preset is one row of this table (the thesis row is the defaults):
_GEOMETRY_FIELDS = ("num_envs", "num_steps", "num_iterations", "actor_epochs", "critic_epochs", "num_minibatches")
_GEOMETRY = {
    "thesis": (4, 1000, 4000, 80, 80, 1),
    "authors": (1, 4000, 4000, 80, 80, 1),
    "fast": (64, 16, 600, 4, 8, 4),
    "tiny": (4, 8, 4, 2, 2, 2),
}
# the fast preset's environment: 40 ms actions, 3 s episodes, the hover bonus (see preset())
_FAST_ENV = {"action_repeat": 40, "episode_length": 3000, "hover_bonus": 3.0, "hover_bonus_radius": 0.2}
# what the fast, tiny and authors presets take from common PPO practice: normalised advantages, learned sigma
_PRACTICE = {"normalize_adv": True, "learn_sigma": True}
# preset -> (environment class, its fields, the other PPOConfig fields)
_PRESET_FIELDS: dict[str, tuple[type, dict[str, Any], dict[str, Any]]] = {
    "thesis": (EnvConfig, {"action_repeat": 1, "episode_length": 1000}, {"init": "orthogonal"}),
    "authors": (
        AuthorsEnvConfig,
        {},
        {
            **_PRACTICE,
            "critic_target": "rtg",
            "log_std_init": -0.5,
            "lr_critic": 4e-4,
            "target_kl": 0.01,
            "desync_episodes": False,
            "reset_every_iteration": True,
            "init": "torch",
        },
    ),
    "fast": (
        EnvConfig,
        {**_FAST_ENV, "fast_trig": True},
        {
            **_PRACTICE,
            "critic_target": "gae",
            "log_std_init": -1.5,
            "max_grad_norm": 0.5,
            "lr_actor": 5e-4,
            "lr_critic": 3e-3,
            "gamma": 0.98,
            "reward_scale": 0.1,
            "obs_scale": FAST_OBS_SCALE,
            "anneal_start": 200,
            "anneal_final": 0.1,
        },
    ),
    "tiny": (
        EnvConfig,
        {"action_repeat": 10, "episode_length": 100, "fast_trig": True},
        {**_PRACTICE, "critic_target": "gae", "hidden": 16, "max_grad_norm": 0.5},
    ),
}
_GPU = {
    "num_envs": GPU_ENVS,
    "num_steps": GPU_STEPS,
    "joint_epochs": True,
    "actor_epochs": GPU_EPOCHS,
    "critic_epochs": GPU_EPOCHS,
    "anneal_start": None,
}
# the gpu preset's iteration counts were measured with 1 s episodes and no hover bonus
_GPU_ENV = {"episode_length": 1000, "hover_bonus": 0.0}


def make_env(
    config: PPOConfig, reward_weights: tuple[ArrayLike, ArrayLike] | None = None
) -> QuadrotorEnv | AuthorsHoverEnv:
    """The environment of ``config.env`` (:class:`QuadrotorEnv` or, for an :class:`AuthorsEnvConfig`,
    :class:`AuthorsHoverEnv`), optionally with traced reward weights ``(w_p, w_tau)``."""
    if isinstance(config.env, AuthorsEnvConfig):
        return AuthorsHoverEnv(config.env, reward_weights=reward_weights)
    return QuadrotorEnv(config.env, reward_weights=reward_weights)


class Transition(NamedTuple):
    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array
    done: jax.Array


class RunnerState(NamedTuple):
    """Everything one training run carries between iterations (a pytree of arrays)."""

    params: Any
    opt_actor: Any
    opt_critic: Any
    env_state: Any
    steps: jax.Array  # (num_envs,) agent steps into the current episode
    ep_return: jax.Array  # (num_envs,) return of the current episode so far
    v_avg: jax.Array  # last logged V_avg
    key: jax.Array
    iteration: jax.Array
    hparams: HParams


def actor_lr_factor(config: PPOConfig, iteration: ArrayLike) -> jax.Array:
    """The multiplier of the actor's step size alpha at ``iteration`` (0-based, as ``RunnerState.iteration``).

    1 before ``config.anneal_start``, then linear down to ``config.anneal_final`` at ``num_iterations``
    (held there if the run is extended): ``1 - (1 - anneal_final) clip((i - anneal_start) / (num_iterations -
    anneal_start), 0, 1)``. Always 1 when ``anneal_start`` is None.
    """
    dtype = jnp.float32
    if config.anneal_start is None:
        return jnp.ones((), dtype)
    span = max(1, config.num_iterations - config.anneal_start)
    frac = jnp.clip((jnp.asarray(iteration) - config.anneal_start).astype(dtype) / span, 0.0, 1.0)
    return 1.0 - (1.0 - config.anneal_final) * frac


def _split_params(params: nets.Params) -> tuple[nets.Params, nets.Params]:
    return {"actor": params["actor"], "log_std": params["log_std"]}, {"critic": params["critic"]}


def make_train(config: PPOConfig, env: Any = None) -> Trainer:
    """Build a pure ``train(key, hparams=None) -> {"runner_state", "metrics"}``.

    ``env`` (default :func:`make_env`) may be any environment with the Brax ``Env`` API whose
    ``done`` flags terminations only (truncation is handled here, at ``config.env.episode_length``).

    ``train.init(key, hparams) -> RunnerState`` and ``train.update(runner_state) -> (runner_state,
    metrics)`` (one iteration) are exposed for chunked runs (the CLI checkpoints between chunks);
    ``train.run(runner_state, n) -> (runner_state, metrics)`` scans ``n`` iterations.
    ``train.rollout(runner_state) -> (runner_state, traj, fin_sum, fin_cnt)`` and ``train.learn(*that)``
    are the two halves of ``update``.
    ``metrics`` has leading dimension ``num_iterations``: ``v_avg``, ``episodes``, ``crash_rate``,
    ``reward_mean``, ``actor_loss``, ``critic_loss``, ``sigma``, ``env_steps`` (physics steps so far).
    """
    env = make_env(config) if env is None else env
    N, S = config.num_envs, config.num_steps
    T_agent = config.env.actions_per_episode
    batch = N * S
    mb = batch // config.num_minibatches
    dtype = jnp.float32

    def optimisers(hp: HParams) -> tuple[optax.GradientTransformation, optax.GradientTransformation]:
        def opt(lr):
            parts = [] if config.max_grad_norm is None else [optax.clip_by_global_norm(config.max_grad_norm)]
            chain = optax.chain(*parts, optax.scale_by_adam(), optax.scale_by_learning_rate(lr))
            return optax.flatten(chain) if config.flat_optimizer else chain

        return opt(hp.lr_actor), opt(hp.lr_critic)

    def init(key: jax.Array, hparams: HParams | None = None) -> RunnerState:
        hp = config.hparams(dtype) if hparams is None else HParams(*(jnp.asarray(h, dtype) for h in hparams))
        key, k_net, k_env = jax.random.split(key, 3)
        params = nets.init_actor_critic(
            k_net,
            env.observation_size,
            env.action_size,
            config.hidden,
            config.log_std_init,
            dtype,
            config.obs_scale,
            kind=config.init,
        )
        oa, oc = optimisers(hp)
        pa, pc = _split_params(params)
        k_env, k_steps = jax.random.split(k_env)
        env_state = jax.vmap(env.reset)(jax.random.split(k_env, N))
        # desynchronise the episodes: env i starts as if already steps0[i] actions into its first
        # episode, so every batch mixes all phases of an episode (with lock-step episodes each
        # iteration sees one narrow time slice and the updates chase a moving target)
        steps0 = (
            jax.random.randint(k_steps, (N,), 0, T_agent, jnp.int32)
            if config.desync_episodes
            else jnp.zeros((N,), jnp.int32)
        )
        z = jnp.zeros((N,), dtype)
        return RunnerState(
            params,
            oa.init(pa),
            oc.init(pc),
            env_state,
            steps0,
            z,
            jnp.zeros((), dtype),
            key,
            jnp.zeros((), jnp.int32),
            hp,
        )

    def rollout(rs: RunnerState) -> tuple[RunnerState, Transition, jax.Array, jax.Array]:
        def env_step(carry, _):
            env_state, steps, ep_ret, key, fin_sum, fin_cnt = carry
            key, k_act, k_reset = jax.random.split(key, 3)
            obs = env_state.obs
            mu = nets.actor_mean(rs.params, obs)
            a = nets.sample(k_act, mu, rs.params["log_std"])
            logp = nets.log_prob(mu, rs.params["log_std"], a)
            v = nets.critic(rs.params, obs)
            ns = jax.vmap(env.step)(env_state, a)
            steps = steps + 1
            terminated = ns.done > 0
            truncated = (steps >= T_agent) & ~terminated
            done = terminated | truncated
            ep_ret = ep_ret + ns.reward
            fin_sum = fin_sum + jnp.sum(jnp.where(done, ep_ret, 0.0))
            fin_cnt = fin_cnt + jnp.sum(done).astype(jnp.int32)
            fresh = jax.vmap(env.reset)(jax.random.split(k_reset, N))
            sel = lambda f, s: jnp.where(done.reshape((N,) + (1,) * (s.ndim - 1)), f, s)  # noqa: E731
            next_state = jax.tree_util.tree_map(sel, fresh, ns)
            tr = Transition(obs, a, logp, v, config.reward_scale * ns.reward, ns.obs, terminated, done)
            return (next_state, jnp.where(done, 0, steps), jnp.where(done, 0.0, ep_ret), key, fin_sum, fin_cnt), tr

        key, k_roll = jax.random.split(rs.key)
        env0, steps0, ret0 = rs.env_state, rs.steps, rs.ep_return
        if config.reset_every_iteration:  # Spinning Up: every epoch starts fresh episodes
            k_roll, k_fresh = jax.random.split(k_roll)
            env0 = jax.vmap(env.reset)(jax.random.split(k_fresh, N))
            steps0, ret0 = jnp.zeros_like(steps0), jnp.zeros_like(ret0)
        carry0 = (env0, steps0, ret0, k_roll, jnp.zeros((), dtype), jnp.zeros((), jnp.int32))
        (env_state, steps, ep_ret, _, fin_sum, fin_cnt), traj = jax.lax.scan(
            env_step, carry0, None, length=S, unroll=config.rollout_unroll
        )
        return rs._replace(env_state=env_state, steps=steps, ep_return=ep_ret, key=key), traj, fin_sum, fin_cnt

    def update(rs: RunnerState) -> tuple[RunnerState, dict[str, jax.Array]]:
        return learn(*rollout(rs))

    def learn(
        rs: RunnerState, traj: Transition, fin_sum: jax.Array, fin_cnt: jax.Array
    ) -> tuple[RunnerState, dict[str, jax.Array]]:
        """The second half of an iteration: GAE on the rollout ``traj``, the actor and critic epochs, metrics."""
        hp = rs.hparams
        oa, oc = optimisers(hp._replace(lr_actor=hp.lr_actor * actor_lr_factor(config, rs.iteration)))
        next_v = nets.critic(rs.params, traj.next_obs)
        adv, ret = compute_gae(traj.reward, traj.value, next_v, traj.terminated, traj.done, hp.gamma, hp.gae_lambda)
        if config.critic_target == "rtg":
            ret = compute_rewards_to_go(traj.reward, next_v, traj.terminated, traj.done, hp.gamma)
        flat = jax.tree_util.tree_map(lambda x: x.reshape((batch,) + x.shape[2:]), (traj, adv, ret))

        def actor_loss(pa, data):
            tr, a_, _ = data
            p = {**rs.params, **pa}
            log_std = p["log_std"] if config.learn_sigma else jax.lax.stop_gradient(p["log_std"])
            mu = nets.actor_mean(p, tr.obs)
            logp = nets.log_prob(mu, log_std, tr.action)
            ratio = jnp.exp(logp - tr.log_prob)
            if config.normalize_adv:
                a_ = (a_ - a_.mean()) / (a_.std() + 1e-8)
            obj = clipped_surrogate(ratio, a_, hp.clip_eps)
            return -(obj + hp.ent_coef * nets.entropy(log_std))

        def critic_loss(pc, data):
            tr, _, r_ = data
            rtg = r_
            p = {**rs.params, **pc}
            v = nets.critic(p, tr.obs)
            if config.critic_target == "rtg":
                target = rtg
            elif config.critic_target == "td0":
                v_next = jax.lax.stop_gradient(nets.critic(p, tr.next_obs))
                target = tr.reward + hp.gamma * (1.0 - tr.terminated.astype(dtype)) * v_next
            else:
                target = r_
            return jnp.mean((target - v) ** 2)

        def epochs(loss_fn, opt, params, opt_state, n_epochs, key):
            def one_epoch(c, k):
                params, opt_state = c
                perm = jax.random.permutation(k, batch)
                shuffled = jax.tree_util.tree_map(
                    lambda x: x[perm].reshape((config.num_minibatches, mb) + x.shape[1:]), flat
                )

                def one_mb(c2, data):
                    params, opt_state = c2
                    loss, g = jax.value_and_grad(loss_fn)(params, data)
                    upd, opt_state = opt.update(g, opt_state, params)
                    return (optax.apply_updates(params, upd), opt_state), loss

                (params, opt_state), losses = jax.lax.scan(one_mb, (params, opt_state), shuffled)
                return (params, opt_state), losses.mean()

            (params, opt_state), losses = jax.lax.scan(one_epoch, (params, opt_state), jax.random.split(key, n_epochs))
            return params, opt_state, losses[-1]

        def full_batch_steps(loss_fn, opt, params, opt_state, n):
            """``n`` Adam steps on the whole batch (no shuffling: one minibatch)."""

            def one(c, _):
                params, opt_state = c
                loss, g = jax.value_and_grad(loss_fn)(params, flat)
                upd, opt_state = opt.update(g, opt_state, params)
                return (optax.apply_updates(params, upd), opt_state), loss

            (params, opt_state), losses = jax.lax.scan(one, (params, opt_state), None, length=n)
            return params, opt_state, losses[-1]

        def kl_stopped_actor(params, opt_state):
            """Up to ``actor_epochs`` full-batch policy steps, stopping at the first whose KL (before the
            step) exceeds 1.5 target_kl (Spinning Up). Returns params, state, loss, steps taken, last KL."""
            limit = jnp.asarray(1.5 * config.target_kl, dtype)
            tr = flat[0]

            adv_n = flat[1]
            if config.normalize_adv:  # over the whole batch: Spinning Up's per-epoch normalisation
                adv_n = (adv_n - adv_n.mean()) / (adv_n.std() + 1e-8)

            def loss_kl(pa):
                p = {**rs.params, **pa}
                log_std = p["log_std"] if config.learn_sigma else jax.lax.stop_gradient(p["log_std"])
                logp = nets.log_prob(nets.actor_mean(p, tr.obs), log_std, tr.action)
                obj = clipped_surrogate(jnp.exp(logp - tr.log_prob), adv_n, hp.clip_eps)
                # the approximate KL of Spinning Up, from the same forward pass
                return -(obj + hp.ent_coef * nets.entropy(log_std)), jnp.mean(tr.log_prob - logp)

            def cond(c):
                return (c[0] < config.actor_epochs) & ~c[3]

            def body(c):
                i, params, opt_state, _, _, _ = c
                (loss, kl), g = jax.value_and_grad(loss_kl, has_aux=True)(params)
                stop = kl > limit
                upd, new_state = oa.update(g, opt_state, params)
                new_params = optax.apply_updates(params, upd)
                keep = lambda new, old: jax.tree_util.tree_map(lambda a, b: jnp.where(stop, b, a), new, old)  # noqa: E731
                return (i + jnp.where(stop, 0, 1), keep(new_params, params), keep(new_state, opt_state), stop, kl, loss)

            z = jnp.zeros((), dtype)
            i, params, opt_state, _, kl, loss = jax.lax.while_loop(
                cond, body, (jnp.zeros((), jnp.int32), params, opt_state, jnp.zeros((), bool), z, z)
            )
            return params, opt_state, loss, i, kl

        key, ka, kc = jax.random.split(rs.key, 3)
        pa, pc = _split_params(rs.params)
        extra = {}
        if config.target_kl is not None:
            if config.num_minibatches != 1:
                raise ValueError(
                    f"PPOConfig.target_kl needs num_minibatches = 1 (full-batch steps), got {config.num_minibatches}"
                )
            pa, opt_a, la, n_pi, kl = kl_stopped_actor(pa, rs.opt_actor)
            pc, opt_c, lc = full_batch_steps(critic_loss, oc, pc, rs.opt_critic, config.critic_epochs)
            extra = {"actor_steps": n_pi, "kl": kl}
        elif config.joint_epochs:
            # one pass per minibatch: the two losses touch disjoint parameters, so the gradient of
            # their sum is the pair of separate gradients; each half keeps its own Adam (alpha, beta)
            class _Pair:
                @staticmethod
                def init(p):
                    return (oa.init(p[0]), oc.init(p[1]))

                @staticmethod
                def update(g, st, p):
                    ua, sa = oa.update(g[0], st[0], p[0])
                    uc, sc = oc.update(g[1], st[1], p[1])
                    return (ua, uc), (sa, sc)

            both = lambda p, d: actor_loss(p[0], d) + critic_loss(p[1], d)  # noqa: E731
            (pa, pc), (opt_a, opt_c), l_sum = epochs(
                both, _Pair, (pa, pc), (rs.opt_actor, rs.opt_critic), config.actor_epochs, ka
            )
            la, lc = l_sum, jnp.zeros_like(l_sum)
        else:
            pa, opt_a, la = epochs(actor_loss, oa, pa, rs.opt_actor, config.actor_epochs, ka)
            pc, opt_c, lc = epochs(critic_loss, oc, pc, rs.opt_critic, config.critic_epochs, kc)
        params = {**rs.params, **pa, **pc}
        v_avg = jnp.where(fin_cnt > 0, fin_sum / jnp.maximum(fin_cnt, 1), rs.v_avg)
        it = rs.iteration + 1
        rs = rs._replace(params=params, opt_actor=opt_a, opt_critic=opt_c, key=key, v_avg=v_avg, iteration=it)
        if config.reset_every_iteration:
            # every env started the rollout at t = 0, so its finished episodes cover the steps up to its
            # last episode end: their mean length is that sum over the number of episodes
            t_idx = jnp.arange(S)[:, None]
            covered = jnp.max(jnp.where(traj.done, t_idx + 1, 0), axis=0)
            extra["episode_length"] = jnp.where(fin_cnt > 0, jnp.sum(covered) / jnp.maximum(fin_cnt, 1), 0).astype(
                dtype
            )
        metrics = {
            **extra,
            "v_avg": v_avg,
            "episodes": fin_cnt,
            "crash_rate": jnp.mean(traj.terminated),
            "reward_mean": jnp.mean(traj.reward) / config.reward_scale,
            "actor_loss": la,
            "critic_loss": lc,
            "sigma": jnp.mean(jnp.exp(params["log_std"])),
            "env_steps": it * config.steps_per_iteration,
        }
        return rs, metrics

    def run(rs: RunnerState, n: int) -> tuple[RunnerState, dict[str, jax.Array]]:
        return jax.lax.scan(lambda r, _: update(r), rs, None, length=n)

    return Trainer(config, env, init, update, run, rollout, learn)


@dataclasses.dataclass(frozen=True, eq=False)
class Trainer:
    """The pure training program of :func:`make_train`: ``trainer(key, hparams=None) -> {"runner_state",
    "metrics"}`` trains ``config.num_iterations`` iterations; its steps are exposed for chunked runs.

    Attributes:
      config, env: the configuration and the environment it trains on.
      init: ``init(key, hparams=None) -> RunnerState``.
      update: ``update(runner_state) -> (runner_state, metrics)``, one iteration: ``learn(*rollout(rs))``.
      run: ``run(runner_state, n) -> (runner_state, metrics)``, ``n`` iterations in one scan.
      rollout, learn: the two halves of ``update`` (to time them apart).
    """

    config: PPOConfig
    env: Any
    init: Callable[..., RunnerState]
    update: Callable[[RunnerState], tuple[RunnerState, dict[str, jax.Array]]]
    run: Callable[[RunnerState, int], tuple[RunnerState, dict[str, jax.Array]]]
    rollout: Callable[[RunnerState], tuple[RunnerState, Transition, jax.Array, jax.Array]]
    learn: Callable[..., tuple[RunnerState, dict[str, jax.Array]]]

    def __call__(self, key: jax.Array, hparams: HParams | None = None) -> dict[str, Any]:
        rs = self.init(key, hparams)
        rs, metrics = self.run(rs, self.config.num_iterations)
        return {"runner_state": rs, "metrics": metrics}
