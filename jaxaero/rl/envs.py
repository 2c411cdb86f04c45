"""The Chapter 6 hover environment with the Brax ``Env`` API, in pure JAX.

``QuadrotorEnv(config).reset(rng) -> State`` and ``.step(state, action) -> State``, where
:class:`State` has the fields of ``brax.envs.base.State`` (``pipeline_state, obs, reward, done,
metrics, info``) and a ``replace`` method, so brax's wrappers and trainer can drive it unchanged.
brax is not needed: when it is importable the env also subclasses ``brax.envs.base.Env``.

Plant: the quadrotor (6.23) stepped by (6.24) at ``dt = 1 ms`` with the Section 6.3.1 parameters
(:mod:`jaxaero.models.quadrotor`). ``pipeline_state`` is the physical state
``s = [p, eta, v, omega]`` (12,) and ``obs = s`` (the thesis feeds the state to the networks).

Action: ``a in [-1, 1]^4`` (clipped) mapped to physical inputs ``u = m g (1 + a_0)`` in ``[0, 2 m g]``
N and ``tau_i = tau_max_i a_i`` N m (``tau_max = 0.05`` N m by default); ``action_repeat`` physics
steps per action (1 in the thesis preset: the policy acts every millisecond).

Rewards (6.25)-(6.28) on the state after the step and the applied physical torque:
``r_a = r0 - |v| - |omega|``, ``r_b = r_a - |p|``, ``r_c = r_b - |tau|`` with ``r0 = 1`` if
``-0.5 <= p3 <= 0.5`` else ``-1`` (Euclidean norms, SI units).
Optional shaping (``EnvConfig.hover_bonus``, the ``fast`` preset's): ``+ b exp(-|p|^2 / r^2)``.

Termination (``done = 1``): leaving the flight volume ``|p1|, |p2| <= 3 m, |p3| <= 1.5 m``, tilt
``|phi|, |theta| <= 1.0 rad`` (keeps W(eta) of (2.4) far from its singularity), ``|v_i| <= 10 m/s``,
``|omega_i| <= 15 rad/s``, or a non-finite state. The terminal step's reward gets
``-crash_penalty`` (default 1000): the thesis does not say what happens at the boundary, and r_b,
r_c are negative (about -1 to -4 per step) over most of the volume, so with a small penalty (for example
100 = the value of ``r0 = -1`` forever at gamma = 0.99) crashing early looks better than flying, and
PPO learns to leave the volume. Truncation at
``episode_length`` physics steps is *not* signalled by ``done``; it is the trainer's job (brax's
``EpisodeWrapper``, or :func:`jaxaero.rl.ppo.make_train`), which bootstraps the value at truncation
but not at termination (GAE, (6.15)-(6.16)).

Initial-state distribution (documented, :meth:`QuadrotorEnv.sample_initial_state`), independent
uniforms around the thesis's ``p(0) = [1, 1, 0]``::

    p   = [1, 1, 0] + U(-init_pos_spread, +init_pos_spread)   (default spread [1.5, 1.5, 0.3] m)
    eta = U(-0.1, 0.1) rad,  v = U(-0.2, 0.2) m/s,  omega = U(-0.1, 0.1) rad/s

so training sees both the start of the hover test and the target at the origin.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Any

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike, DTypeLike

from jaxaero._pytree import pytree_dataclass
from jaxaero.models import quadrotor as quad
from jaxaero.models import rlschool as rls

__all__ = [
    "State",
    "EnvConfig",
    "thesis_env",
    "QuadrotorEnv",
    "reward",
    "action_to_input",
    "input_to_action",
    "REWARDS",
    "REWARD_WEIGHTS",
    "P0",
    "AuthorsEnvConfig",
    "AuthorsHoverEnv",
    "authors_reward",
    "PLANTS",
]

REWARDS = ("ra", "rb", "rc")
# (w_p, w_tau) of the traced form r = r_a - w_p |p| - w_tau |tau| (QuadrotorEnv(reward_weights=...)):
# with these 0/1 weights it equals r_a, r_b, r_c bit for bit, so the three rewards can be vmapped
REWARD_WEIGHTS = {"ra": (0.0, 0.0), "rb": (1.0, 0.0), "rc": (1.0, 1.0)}
P0 = (1.0, 1.0, 0.0)


def _configured(config: Any, default: type, overrides: dict[str, Any]) -> Any:
    """``config`` (``default()`` when None) with the keyword ``overrides`` of an environment's constructor."""
    config = config or default()
    return dataclasses.replace(config, **overrides) if overrides else config


@pytree_dataclass
class State:
    """Environment state with the fields of ``brax.envs.base.State`` (flax-free pytree)."""

    pipeline_state: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict = dataclasses.field(default_factory=dict)
    info: dict = dataclasses.field(default_factory=dict)

    def replace(self, **changes: Any) -> "State":
        """Functional update, as ``flax.struct.dataclass.replace`` (used by brax's wrappers)."""
        return dataclasses.replace(self, **changes)


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """Static configuration of :class:`QuadrotorEnv` (hashable; all lengths in physics steps).

    Attributes:
      reward: ``"ra"``, ``"rb"`` or ``"rc"`` ((6.25)-(6.27)).
      dt: physics step of (6.24) [s].
      action_repeat: physics steps per action (>= 1).
      episode_length: T, in physics steps (1000 = 1 s in the thesis).
      tau_max: (3,) torque bounds [N m] for a in [-1, 1].
      thrust_max_factor: thrust range is ``[0, thrust_max_factor m g]`` (default 2).
      pos_limit, tilt_limit, vel_limit, omega_limit: the flight volume (see module docstring).
      crash_penalty: subtracted from the reward of the terminating step.
      init_pos_spread: (3,) half-widths of the initial position box around P0 [m].
      init_eta_spread, init_vel_spread, init_omega_spread: half-widths [rad, m/s, rad/s].
      fast_trig: use the float32 polynomial sin/cos in the plant (throughput).
      physics_unroll: unroll factor of the ``lax.scan`` over the ``action_repeat`` physics steps
        (same arithmetic, fewer loop trips: on a GPU every trip of a compiled loop costs kernel
        launches, so unrolling the 40 physics steps of an action makes one rollout step a few fused
        kernels; on the CPU it changes little). ``True`` unrolls fully.
      hover_bonus, hover_bonus_radius: shaping near the target, not in the thesis: the reward of a step
        gets ``+ hover_bonus exp(-|p|^2 / hover_bonus_radius^2)`` (``p`` after the step, [m]). The cone
        ``-|p|`` of (6.26) pulls with the same force everywhere, and near the target it is balanced by
        the ``-|v| - |omega|`` of moving there: the policies settle a few cm to decimetres away. The
        Gaussian adds a restoring pull that is largest at about ``0.7 hover_bonus_radius``.
        0 (the default): the rewards (6.25)-(6.28) exactly.
    """

    reward: str = "rc"
    dt: float = 1e-3
    action_repeat: int = 1
    episode_length: int = 1000
    tau_max: tuple = (0.05, 0.05, 0.05)
    thrust_max_factor: float = 2.0
    pos_limit: tuple = (3.0, 3.0, 1.5)
    tilt_limit: float = 1.0
    vel_limit: float = 10.0
    omega_limit: float = 15.0
    crash_penalty: float = 1000.0
    init_pos_spread: tuple = (1.5, 1.5, 0.3)
    init_eta_spread: float = 0.1
    init_vel_spread: float = 0.2
    init_omega_spread: float = 0.1
    fast_trig: bool = False
    physics_unroll: int | bool = 1
    hover_bonus: float = 0.0
    hover_bonus_radius: float = 0.1

    def __post_init__(self):
        if self.reward not in REWARDS:
            raise ValueError(f"EnvConfig.reward = {self.reward!r} is invalid: must be one of {REWARDS}")
        if int(self.action_repeat) != self.action_repeat or self.action_repeat < 1:
            raise ValueError(f"EnvConfig.action_repeat = {self.action_repeat} is invalid: must be an integer >= 1")
        if self.episode_length < 1:
            raise ValueError(f"EnvConfig.episode_length = {self.episode_length} is invalid: must be >= 1")
        if not self.dt > 0:
            raise ValueError(f"EnvConfig.dt = {self.dt} is invalid: must be > 0")
        for name in ("tau_max", "pos_limit", "init_pos_spread"):
            v = getattr(self, name)
            if len(v) != 3 or any(not (x >= 0) for x in v):
                raise ValueError(f"EnvConfig.{name} = {v} is invalid: must be 3 numbers >= 0")
        if not self.thrust_max_factor > 1.0:
            raise ValueError(
                f"EnvConfig.thrust_max_factor = {self.thrust_max_factor} is invalid: "
                "must be > 1 (the vehicle must be able to hover)"
            )
        if not 0 < self.tilt_limit < 1.5:
            raise ValueError(f"EnvConfig.tilt_limit = {self.tilt_limit} is invalid: must be in (0, 1.5) rad")

    @property
    def actions_per_episode(self) -> int:
        """T in agent steps (actions)."""
        return max(1, self.episode_length // self.action_repeat)


def action_to_input(a: jax.Array, params: quad.QuadParams, config: EnvConfig | AuthorsEnvConfig) -> jax.Array:
    """Map an action ``a (4,)`` (clipped to [-1, 1]) to ``[u N, tau N m]``."""
    a = jnp.clip(a, -1.0, 1.0)
    mg = params.m * params.g
    k = config.thrust_max_factor - 1.0
    u = mg * (1.0 + k * a[..., 0:1])
    tau = jnp.asarray(config.tau_max, a.dtype) * a[..., 1:4]
    return jnp.concatenate([u.astype(a.dtype), tau], axis=-1)


def input_to_action(u: jax.Array, params: quad.QuadParams, config: EnvConfig | AuthorsEnvConfig) -> jax.Array:
    """Inverse of :func:`action_to_input` (no clipping): physical ``[u, tau]`` -> action."""
    mg = params.m * params.g
    k = config.thrust_max_factor - 1.0
    a0 = (u[..., 0:1] / mg - 1.0) / k
    a1 = u[..., 1:4] / jnp.asarray(config.tau_max, u.dtype)
    return jnp.concatenate([a0.astype(u.dtype), a1], axis=-1)


def reward(name: str, s: jax.Array, tau: jax.Array, weights: tuple[ArrayLike, ArrayLike] | None = None) -> jax.Array:
    """The rewards (6.25)-(6.28) at state ``s (12,)`` with torque ``tau (3,)`` [N m].

    ``weights = (w_p, w_tau)`` (arrays, may be traced; ``name`` is then ignored):
    ``r = r_a - w_p |p| - w_tau |tau|``; :data:`REWARD_WEIGHTS` gives r_a, r_b, r_c exactly (the
    same operations in the same order; subtracting ``0 * x`` and multiplying by 1 are exact).
    """
    p, v, w = s[0:3], s[6:9], s[9:12]
    r0 = jnp.where((p[2] >= -0.5) & (p[2] <= 0.5), 1.0, -1.0).astype(s.dtype)
    r = r0 - jnp.linalg.norm(v) - jnp.linalg.norm(w)
    if weights is not None:
        wp, wt = (jnp.asarray(x, s.dtype) for x in weights)
        return r - wp * jnp.linalg.norm(p) - wt * jnp.linalg.norm(tau)
    if name in ("rb", "rc"):
        r = r - jnp.linalg.norm(p)
    if name == "rc":
        r = r - jnp.linalg.norm(tau)
    if name not in REWARDS:
        raise ValueError(f"reward = {name!r} is invalid: must be one of {REWARDS}")
    return r


def _base() -> type:
    try:  # subclass brax's Env when brax is importable, so isinstance checks in brax pass
        from brax.envs.base import Env as _BraxEnv  # noqa: PLC0415

        return _BraxEnv
    except Exception:  # brax missing or broken on this jax: plain duck typing
        return object


if TYPE_CHECKING:  # the checker cannot follow a base chosen at import time; it sees the plain one
    _EnvBase = object
else:
    _EnvBase = _base()


class _Env(_EnvBase):
    """What both environments answer the same way in Brax's ``Env`` API."""

    @property
    def backend(self) -> str:
        return "jaxaero"

    @property
    def unwrapped(self) -> "_Env":
        return self


class QuadrotorEnv(_Env):
    """Hover of the Chapter 6 quadrotor with the Brax ``Env`` API (see the module docstring).

    Args:
      config: :class:`EnvConfig` (or keyword overrides of it).
      params: :class:`jaxaero.models.quadrotor.QuadParams` (default Section 6.3.1).
      reward_weights: optional ``(w_p, w_tau)`` (arrays, may be traced, e.g. vmapped over runs):
        the reward is then ``r_a - w_p |p| - w_tau |tau|`` instead of ``config.reward``
        (:data:`REWARD_WEIGHTS`: r_a, r_b, r_c in one vmapped program).
    """

    def __init__(
        self,
        config: EnvConfig | None = None,
        params: quad.QuadParams | None = None,
        reward_weights: tuple[ArrayLike, ArrayLike] | None = None,
        **kw: Any,
    ) -> None:
        self.config = config = _configured(config, EnvConfig, kw)
        self.params = params or quad.QuadParams.section_6_3_1()
        self.reward_weights = reward_weights

    # ---- brax Env properties
    @property
    def observation_size(self) -> int:
        return quad.N_STATE

    @property
    def action_size(self) -> int:
        return quad.N_INPUT

    @property
    def dt(self) -> float:
        """Control period [s] (physics dt times action_repeat)."""
        return self.config.dt * self.config.action_repeat

    # ---- dynamics
    def sample_initial_state(self, rng: jax.Array, dtype: DTypeLike = jnp.float32) -> jax.Array:
        """Draw ``s(0) (12,)`` from the documented distribution around ``P0 = [1, 1, 0]``."""
        c = self.config
        lo_hi = jnp.concatenate(
            [
                jnp.asarray(c.init_pos_spread),
                jnp.full(3, c.init_eta_spread),
                jnp.full(3, c.init_vel_spread),
                jnp.full(3, c.init_omega_spread),
            ]
        )
        z = jax.random.uniform(rng, (12,), dtype, -1.0, 1.0)
        center = jnp.zeros(12, dtype).at[0:3].set(jnp.asarray(P0, dtype))
        return (center + lo_hi.astype(dtype) * z).astype(dtype)

    def out_of_volume(self, s: jax.Array) -> jax.Array:
        """True when ``s`` is outside the flight volume (or non-finite)."""
        c = self.config
        bad = jnp.any(jnp.abs(s[0:3]) > jnp.asarray(c.pos_limit, s.dtype))
        bad |= jnp.any(jnp.abs(s[3:5]) > c.tilt_limit)
        bad |= jnp.any(jnp.abs(s[6:9]) > c.vel_limit)
        bad |= jnp.any(jnp.abs(s[9:12]) > c.omega_limit)
        return bad | ~jnp.all(jnp.isfinite(s))

    def reset_to(self, s0: ArrayLike) -> State:
        """A :class:`State` at a given physical state ``s0 (12,)``."""
        s0 = jnp.asarray(s0)
        z = jnp.zeros((), s0.dtype)
        return State(pipeline_state=s0, obs=s0, reward=z, done=z, metrics={"reward_r0": z, "tilt": z}, info={})

    def reset(self, rng: jax.Array) -> State:
        """Brax API: a fresh episode from the initial-state distribution."""
        return self.reset_to(self.sample_initial_state(rng))

    def step(self, state: State, action: ArrayLike) -> State:
        """Brax API: apply ``action (4,)`` for ``action_repeat`` physics steps of (6.24).

        A non-finite action or state ends the episode as a crash (``done = 1``, the crash penalty) with the
        state frozen at the last finite one and a finite reward: never a NaN for the learner. (No separate
        flag in ``metrics``: a new field would change the runner state that checkpoints store.)"""
        c = self.config
        s = state.pipeline_state
        action = jnp.asarray(action, s.dtype)
        if action.shape != (self.action_size,):
            raise ValueError(
                f"action has shape {action.shape}; expected ({self.action_size},) = [u, tau1, tau2, "
                f"tau3] in [-1, 1]" + (" (one env per call: jax.vmap for a batch)" if action.ndim > 1 else "")
            )
        uin = action_to_input(action, self.params, c)

        def sub(x, _):
            xn = quad.step(x, uin, self.params, c.dt, fast_trig=c.fast_trig)
            return xn, None

        if c.action_repeat == 1:
            s_next = sub(s, None)[0]
        else:
            s_next = jax.lax.scan(sub, s, None, length=c.action_repeat, unroll=c.physics_unroll)[0]
        finite_in = jnp.isfinite(uin)
        crashed = self.out_of_volume(s_next) | ~jnp.all(finite_in)  # out_of_volume: non-finite states too
        # never hand NaN/inf to the learner: freeze a non-finite state at the last good one
        s_next = jnp.where(jnp.all(jnp.isfinite(s_next)), s_next, s)
        r = reward(
            c.reward, s_next, jnp.where(finite_in, uin, 0.0)[1:4], self.reward_weights
        ) - c.crash_penalty * crashed.astype(s.dtype)
        if c.hover_bonus:
            r = r + c.hover_bonus * jnp.exp(-jnp.sum(s_next[0:3] ** 2) / c.hover_bonus_radius**2)
        # once done, stay done (brax semantics: the trainer resets)
        done = jnp.maximum(state.done, crashed.astype(s.dtype))
        metrics = {
            "reward_r0": jnp.where((s_next[2] >= -0.5) & (s_next[2] <= 0.5), 1.0, -1.0).astype(s.dtype),
            "tilt": jnp.max(jnp.abs(s_next[3:5])),
        }
        return state.replace(pipeline_state=s_next, obs=s_next, reward=r.astype(s.dtype), done=done, metrics=metrics)


# ----------------------------------------------------------------------------------------------
# The training protocol of the Chapter 6 code: 10 ms actions, 10 s episodes, RLSchool's hover reward

PLANTS = ("rlschool", "thesis")


def thesis_env(env: Any, what: str) -> EnvConfig:
    """``env`` if it is the (6.23) hover task's :class:`EnvConfig`; else a ValueError saying that ``what``
    (the run or call that brought it) trained on another environment (the authors' protocol)."""
    if not isinstance(env, EnvConfig):
        raise ValueError(f"{what} trained on {type(env).__name__}: this flies the (6.23) hover task of EnvConfig")
    return env


@dataclasses.dataclass(frozen=True)
class AuthorsEnvConfig:
    """Static configuration of :class:`AuthorsHoverEnv` (hashable).

    Attributes:
      plant: ``"rlschool"`` (the voltage-driven quadrotor of :mod:`jaxaero.models.rlschool`, actions mapped
        linearly from ``[-1, 1]`` to ``[u_min, u_max]`` = [0.1, 15] V) or ``"thesis"`` ((6.23) stepped by
        (6.24), actions ``[u, tau]`` mapped as in :func:`action_to_input`).
      reward: ``"ra"``, ``"rb"`` or ``"rc"`` (which of ``-|p|``, ``-|tau_prop|`` are added; see
        :func:`authors_reward`).
      dt: physics step [s] (1 ms).
      control_dt: the period of an action [s] (10 ms); the power term is ``control_dt * P``.
      substeps: physics steps per action. The simulator runs ``int(control_dt / precision)`` steps; the
        training code's record is **9** per 10 ms action (the default), which is what that integer
        division gives when the period is held in float32 (``float32(0.01) / 0.001 = 9.99999978``;
        in float64 it is exactly 10). So an action lasts 9 ms of simulated time while the power
        term counts 10 ms. ``None``: ``int(control_dt / dt)`` in float64 (10, the intended timing).
      episode_actions: actions per episode (1000 = 10 s), then a truncation (bootstrapped).
      height: altitude of the reset above the ground [m] (5); the ground is a collision.
      healthy_reward, power_cap, hover_band, in_band_reward, out_band_floor: the reward constants
        (1, 1, 0.5 m, +10, -20).
      fail_range, fail_velocity, fail_omega: the simulator's failure bounds on |p|, |v|, |omega|
        (1000 m, 100 m/s, 1000 rad/s): termination.
      tau_max, thrust_max_factor: the action map of the ``thesis`` plant (as :class:`EnvConfig`).
      physics_unroll: unroll of the scan over the substeps (``True``: fully; one loop trip per action).
    """

    plant: str = "rlschool"
    reward: str = "rb"
    dt: float = 1e-3
    control_dt: float = 1e-2
    substeps: int | None = 9
    episode_actions: int = 1000
    height: float = 5.0
    healthy_reward: float = 1.0
    power_cap: float = 1.0
    hover_band: float = 0.5
    in_band_reward: float = 10.0
    out_band_floor: float = -20.0
    fail_range: float = 1000.0
    fail_velocity: float = 100.0
    fail_omega: float = 1000.0
    tau_max: tuple = (0.05, 0.05, 0.05)
    thrust_max_factor: float = 2.0
    physics_unroll: int | bool = True

    def __post_init__(self):
        if self.plant not in PLANTS:
            raise ValueError(f"AuthorsEnvConfig.plant = {self.plant!r} is invalid: must be one of {PLANTS}")
        if self.reward not in REWARDS:
            raise ValueError(f"AuthorsEnvConfig.reward = {self.reward!r} is invalid: must be one of {REWARDS}")
        if not (self.dt > 0 and self.control_dt >= self.dt):
            raise ValueError(
                f"AuthorsEnvConfig.dt = {self.dt}, control_dt = {self.control_dt} are invalid: "
                "need 0 < dt <= control_dt"
            )
        if self.substeps is not None and (int(self.substeps) != self.substeps or self.substeps < 1):
            raise ValueError(f"AuthorsEnvConfig.substeps = {self.substeps} is invalid: must be None or an integer >= 1")
        if int(self.episode_actions) != self.episode_actions or self.episode_actions < 1:
            raise ValueError(
                f"AuthorsEnvConfig.episode_actions = {self.episode_actions} is invalid: must be an integer >= 1"
            )
        for name in ("height", "hover_band", "fail_range", "fail_velocity", "fail_omega", "power_cap"):
            if not getattr(self, name) > 0:
                raise ValueError(f"AuthorsEnvConfig.{name} = {getattr(self, name)} is invalid: must be > 0")
        if not self.thrust_max_factor > 1.0:
            raise ValueError(f"AuthorsEnvConfig.thrust_max_factor = {self.thrust_max_factor} is invalid: must be > 1")

    @property
    def n_substeps(self) -> int:
        """Physics steps per action (``substeps``, or ``int(control_dt / dt)`` when it is None)."""
        return int(self.substeps) if self.substeps is not None else int(self.control_dt / self.dt + 1e-9)

    # the names the trainer reads (all in physics steps, as EnvConfig's)
    @property
    def action_repeat(self) -> int:
        return self.n_substeps

    @property
    def episode_length(self) -> int:
        return self.episode_actions * self.n_substeps

    @property
    def actions_per_episode(self) -> int:
        return int(self.episode_actions)


def authors_reward(
    config: AuthorsEnvConfig,
    power: jax.Array,
    crashed: jax.Array,
    v: jax.Array,
    omega: jax.Array,
    p: jax.Array,
    tau_prop: jax.Array,
    dz: jax.Array,
    weights: tuple[ArrayLike, ArrayLike],
) -> jax.Array:
    """The per-action reward of the training code (all weights 1), with ``weights = (w_p, w_tau)``::

        r = -min(control_dt P, power_cap) + healthy (0 when crashed) - |v| - |omega| - w_p |p| - w_tau |tau_prop|
            + (in_band_reward if |dz| < hover_band else max(out_band_floor, hover_band - |dz|))

    ``P`` [W] the electrical power of the motors, ``v`` [m/s] the velocity, ``omega`` [rad/s] the body rate,
    ``p`` [m] the position from the reset point, ``tau_prop`` [N m] the propeller (or commanded) torque,
    ``dz`` [m] the altitude change since the reset. (w_p, w_tau) = (0, 0), (1, 0), (1, 1): r_a, r_b, r_c.
    Scalars in, a scalar out (the dtype of ``v``)."""
    dt_ = v.dtype
    wp, wt = (jnp.asarray(x, dt_) for x in weights)
    r = -jnp.minimum(config.control_dt * power, config.power_cap).astype(dt_)
    r = r + jnp.where(crashed, 0.0, config.healthy_reward).astype(dt_)
    r = r - jnp.linalg.norm(v) - jnp.linalg.norm(omega) - wp * jnp.linalg.norm(p) - wt * jnp.linalg.norm(tau_prop)
    adz = jnp.abs(dz)
    band = jnp.where(
        adz < config.hover_band, config.in_band_reward, jnp.maximum(config.out_band_floor, config.hover_band - adz)
    )
    return (r + band).astype(dt_)


class AuthorsHoverEnv(_Env):
    """Hover at 5 m with the training protocol of the Chapter 6 code, with the Brax ``Env`` API.

    One action lasts ``config.n_substeps`` physics steps of ``config.dt``; the reset is at rest at the
    origin (level, rotors stopped for the ``rlschool`` plant), ``config.height`` above the ground, with no
    noise, so every episode starts from the same state. Termination (``done = 1``): the ground
    (altitude below 0), the failure bounds, or a non-finite state or action (the state is then frozen
    at the last finite one). Truncation after ``episode_actions`` actions is the trainer's.

    Observations: ``rlschool``, the simulator's 16 sensor values (:func:`jaxaero.models.rlschool.observation`);
    ``thesis``, the state ``[p, eta, v, omega]`` (12,) of (6.23) (NED: altitude is ``-p3``).

    Args:
      config: :class:`AuthorsEnvConfig` (or keyword overrides of it).
      params: :class:`jaxaero.models.rlschool.RLSchoolParams` or
        :class:`jaxaero.models.quadrotor.QuadParams` (defaults: the simulator's, Section 6.3.1).
      reward_weights: optional traced ``(w_p, w_tau)`` (vmap over the three rewards); default from
        ``config.reward`` (:data:`REWARD_WEIGHTS`).
    """

    def __init__(
        self,
        config: AuthorsEnvConfig | None = None,
        params: rls.RLSchoolParams | quad.QuadParams | None = None,
        reward_weights: tuple[ArrayLike, ArrayLike] | None = None,
        **kw: Any,
    ) -> None:
        self.config = config = _configured(config, AuthorsEnvConfig, kw)
        if params is None:
            params = rls.RLSchoolParams() if config.plant == "rlschool" else quad.QuadParams.section_6_3_1()
        self.params: Any = params  # RLSchoolParams for the rlschool plant, QuadParams for (6.23)
        self.reward_weights = REWARD_WEIGHTS[config.reward] if reward_weights is None else reward_weights

    @property
    def observation_size(self) -> int:
        return rls.N_OBS if self.config.plant == "rlschool" else quad.N_STATE

    @property
    def action_size(self) -> int:
        return 4

    @property
    def dt(self) -> float:
        """The control period of the reward [s] (``config.control_dt``)."""
        return self.config.control_dt

    def _obs(self, x):
        if self.config.plant == "rlschool":
            return rls.observation(x, self.params, self.config.height).astype(x.p.dtype)
        return x

    def initial_state(self, dtype: DTypeLike = jnp.float32) -> Any:
        """The reset's physical state (at rest at the origin, level)."""
        return rls.at_rest(dtype) if self.config.plant == "rlschool" else jnp.zeros(quad.N_STATE, dtype)

    def reset_to(self, x: Any) -> State:
        """A :class:`State` at the physical state ``x``."""
        z = jnp.zeros((), jax.tree_util.tree_leaves(x)[0].dtype)
        return State(
            pipeline_state=x,
            obs=self._obs(x),
            reward=z,
            done=z,
            metrics={"power": z, "altitude": z + self.config.height},
            info={},
        )

    def reset(self, rng: jax.Array) -> State:
        """Brax API: the deterministic reset (``rng`` is unused; the protocol has no initial noise)."""
        del rng
        return self.reset_to(self.initial_state())

    def step(self, state: State, action: ArrayLike) -> State:
        """Brax API: hold ``action (4,)`` for ``n_substeps`` physics steps, then reward and termination."""
        c = self.config
        x = state.pipeline_state
        dt_ = jax.tree_util.tree_leaves(x)[0].dtype
        action = jnp.asarray(action, dt_)
        if action.shape != (4,):
            raise ValueError(
                f"action has shape {action.shape}; expected (4,) in [-1, 1]"
                + (" (one env per call: jax.vmap for a batch)" if action.ndim > 1 else "")
            )
        finite_in = jnp.all(jnp.isfinite(action))
        action = jnp.where(finite_in, action, 0.0)
        xn: Any  # the simulator's state (rlschool) or the (12,) state of (6.23)
        if c.plant == "rlschool":
            U = rls.voltage_from_action(action, self.params)
            xn = rls.advance(x, U, self.params, c.n_substeps, unroll=c.physics_unroll)
            finite = jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(xn)]))
            xn = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), xn, x)
            p, v, omega, tau, power = xn.p, xn.v, xn.omega, xn.tau_prop, xn.power
            dz = xn.p[2]
        else:
            uin = action_to_input(action, self.params, c)
            xn = jax.lax.scan(
                lambda s, _: (quad.step(s, uin, self.params, c.dt), None),
                x,
                None,
                length=c.n_substeps,
                unroll=c.physics_unroll,
            )[0]
            finite = jnp.all(jnp.isfinite(xn))
            xn = jnp.where(finite, xn, x)
            p, v, omega, tau, power = xn[0:3], xn[6:9], xn[9:12], uin[1:4], jnp.zeros((), dt_)
            dz = -xn[2]
        altitude = c.height + dz
        bounds = (
            (jnp.linalg.norm(p) > c.fail_range)
            | (jnp.linalg.norm(v) > c.fail_velocity)
            | (jnp.linalg.norm(omega) > c.fail_omega)
        )
        crashed = (altitude < 0.0) | bounds | ~finite | ~finite_in
        r = authors_reward(c, power, crashed, v, omega, p, tau, dz, self.reward_weights)
        done = jnp.maximum(state.done, crashed.astype(dt_))
        return state.replace(
            pipeline_state=xn,
            obs=self._obs(xn),
            reward=r,
            done=done,
            metrics={"power": jnp.asarray(power, dt_), "altitude": altitude.astype(dt_)},
        )
