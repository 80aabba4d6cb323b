"""PPO as one compiled function: rollout, GAE, epochs and minibatches under `lax.scan`.

`make_train(env, space, config)` returns a `Trainer` whose pieces are pure:

* `init(key) -> TrainState`
* `iterate(state, n) -> (state, metrics)`: n PPO iterations in one XLA call,
  metrics stacked per iteration. The host loop (train.py, logging,
  checkpoints) calls this in chunks.
* `train(key) -> (state, metrics)`: the whole run in one call, for
  benchmarks. Over seeds, vmap `iterate` over per-seed `init` states
  (docs/cluster.md): `jax.vmap(train)`, init and training in one program,
  can hang XLA:CPU's two-thread pool in the orthogonal initializer's QR.
"""

from __future__ import annotations

import functools
from typing import Any, Callable, NamedTuple, Protocol

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax import struct

from armjax.curriculum import CurriculumState
from armjax.envs.base import Env, State, switch_on_count, vector_step
from armjax.normalize import RunningStats
from armjax.ppo import losses
from armjax.ppo.config import PPOConfig
from armjax.ppo.networks import ActorCritic
from armjax.spaces.base import ActionSpace

@struct.dataclass
class TrainState:
    params: Any
    opt_state: Any
    obs_stats: RunningStats
    # discounted return per env and its running stats, for reward scaling
    return_stats: RunningStats
    running_return: jax.Array
    env_state: State
    key: jax.Array
    iteration: jax.Array
    env_steps: jax.Array
    # the task schedule's state (a curriculum's stage and rolling success;
    # zeros without one)
    curriculum: CurriculumState


class Transition(NamedTuple):
    obs: jax.Array  # normalized, as the policy saw it
    action: jax.Array
    logp: jax.Array
    value: jax.Array
    reward: jax.Array
    done: jax.Array
    truncation: jax.Array
    final_value: jax.Array
    metrics: dict


class TaskSchedule(Protocol):
    """What `make_train` asks of a task schedule (a curriculum)."""

    def task(self, state: CurriculumState, batch: int) -> dict[str, jax.Array]: ...

    def update(self, state: CurriculumState, summary: dict[str, jax.Array]) -> tuple[CurriculumState, dict]: ...


class Trainer(NamedTuple):
    config: PPOConfig
    network: nn.Module
    init: Callable[[jax.Array], TrainState]
    iterate: Callable[[TrainState, int], tuple[TrainState, dict]]
    train: Callable[[jax.Array], tuple[TrainState, dict]]
    policy: Callable[..., Any]  # (params, obs_stats, obs, key=None) -> the space's actions
    decode: Callable[..., jax.Array]  # (the space's actions, env_state=None) -> env commands
    act: Callable[..., jax.Array]  # (params, obs_stats, obs, key=None, env_state=None) -> env commands


def episode_summary(metrics: dict, axis_name: str | None = None) -> dict:
    """Per-iteration figures from a rollout's per-step env metrics (T, N).

    With `axis_name`, pooled over the replicas of that axis: sums add up,
    per-episode rates are taken over all replicas' episodes, means averaged.
    """
    sums = {k: metrics[k].sum() for k in ("episode_end", "success", "collision", "episode_return",
                                          "episode_length", "nan_actions", "physics_resets")}
    means = {k: v.mean() for k, v in metrics.items() if k == "distance" or k.startswith("reward/")}
    if axis_name is not None:
        sums, means = jax.lax.psum(sums, axis_name), jax.lax.pmean(means, axis_name)
    n = jnp.maximum(sums["episode_end"], 1.0)
    return {
        "episodes": sums["episode_end"],
        "success_rate": sums["success"] / n,
        "collision_rate": sums["collision"] / n,
        "episode_return": sums["episode_return"] / n,
        "episode_length": sums["episode_length"] / n,
        "nan_actions": sums["nan_actions"],
        "physics_resets": sums["physics_resets"],
        **means,
    }


def deal_steps(batch: Any, key: jax.Array, num_minibatches: int) -> Any:
    """A rollout's (T, E, ...) leaves as (num_minibatches, T·E / num_minibatches, ...):
    every env step on its own, in one random order."""
    flat = jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), batch)
    n = jax.tree.leaves(flat)[0].shape[0]
    perm = jax.random.permutation(key, n)
    return jax.tree.map(lambda x: x[perm].reshape((num_minibatches, n // num_minibatches) + x.shape[1:]), flat)


def deal_strata(batch: Any, key: jax.Array, num_minibatches: int) -> Any:
    """As `deal_steps`, stratified by time: every minibatch takes E / M envs
    at each of the T steps, a window at a random offset per step over one
    random order of the envs. An env then falls into a minibatch at a
    binomial number of its steps, as under `deal_steps`, for one sort of E
    keys (argsort of random bits) where `permutation` sorts T·E keys twice."""
    t, e = jax.tree.leaves(batch)[0].shape[:2]
    k_order, k_shift = jax.random.split(key)
    order = jnp.argsort(jax.random.bits(k_order, (e,)))
    shift = jax.random.randint(k_shift, (t, 1), 0, e)
    index = order[(jnp.arange(e)[None, :] + shift) % e]  # (T, E): step t's envs, minibatch by minibatch

    def one(x):
        x = jnp.take_along_axis(x, index.reshape(index.shape + (1,) * (x.ndim - 2)), axis=1)
        x = x.reshape((t, num_minibatches, e // num_minibatches) + x.shape[2:])
        return jnp.swapaxes(x, 0, 1).reshape((num_minibatches, t * e // num_minibatches) + x.shape[3:])

    return jax.tree.map(one, batch)


DEALS = {"steps": deal_steps, "strata": deal_strata}  # ppo.shuffle


def values_where(
    value_fn: Callable[[jax.Array], jax.Array], obs: jax.Array, mask: jax.Array, max_rows: int
) -> jax.Array:
    """`where(mask, value_fn(obs), 0)` over a (N, ...) batch, evaluating
    `value_fn` only on the masked rows when at most `max_rows` are set.

    The rollout needs the critic's value of an episode's last observation only
    where the time limit cut it (GAE bootstraps nowhere else), and few are cut
    in any one step: the critic then runs on a compact batch of them.
    """
    n = mask.shape[0]

    def some(idx: jax.Array, _) -> jax.Array:
        v = value_fn(obs[jnp.minimum(idx, n - 1)])
        return jnp.zeros(n).at[idx].set(v, mode="drop")

    def every(_) -> jax.Array:
        return jnp.where(mask, value_fn(obs), 0.0)

    if max_rows >= n:
        return every(None)
    return switch_on_count(mask, [max_rows], lambda _: jnp.zeros(n), some, every, None)


def make_train(
    env: Env,
    space: ActionSpace,
    config: PPOConfig,
    axis_name: str | None = None,
    schedule: TaskSchedule | None = None,
) -> Trainer:
    """Builds the compiled PPO pieces for `env` with actions from `space`.

    With `axis_name`, the pieces run as one replica per device of that mapped
    axis (`armjax.parallel`): each replica steps its own `config.num_envs`
    environments with its own random draws; gradients, statistics, metrics
    and the curriculum's success rate are pooled across the axis, so the
    parameters stay identical on every replica.
    With a `schedule` (`armjax.curriculum.schedule`), episodes are drawn with
    the task parameters it gives for its state, which it updates from each
    iteration's episode summary.
    """
    c = config
    network = ActorCritic(
        policy_head=space.head(), hidden=c.hidden, activation=c.activation, shared=c.shared_trunk
    )
    updates_per_iteration = c.num_epochs * c.num_minibatches
    if c.anneal_lr:
        lr = optax.linear_schedule(c.learning_rate, 0.0, c.num_iterations * updates_per_iteration)
    else:
        lr = c.learning_rate
    optimizer = optax.chain(optax.clip_by_global_norm(c.max_grad_norm), optax.adam(lr, eps=1e-5))
    v_reset = jax.vmap(env.reset)
    max_resets = max(1, int(c.num_envs * c.max_reset_fraction))

    def v_step(states: State, actions: jax.Array) -> State:
        return vector_step(env, states, actions, max_resets)

    def decode(action: Any, env_state: State | None = None) -> jax.Array:
        """The space's actions as what the environment takes, (N, nu) joint
        commands in [-1, 1]; `env_state` for spaces that decode from the
        arm's pose (Cartesian steps, hybrids)."""
        return space.decode(action, env, env_state)

    def normalize(stats: RunningStats, obs: jax.Array) -> jax.Array:
        return stats.normalize(obs) if c.normalize_observations else obs

    def own(key: jax.Array) -> jax.Array:
        """`key` made distinct per replica (unchanged without an axis)."""
        return key if axis_name is None else jax.random.fold_in(key, jax.lax.axis_index(axis_name))

    def init(key: jax.Array) -> TrainState:
        k_net, k_env, k_run = jax.random.split(key, 3)
        params = network.init(k_net, jnp.zeros((1, env.observation_size)))
        env_keys = jax.random.split(own(k_env), c.num_envs)
        if schedule is None:
            env_state = v_reset(env_keys)
        else:
            env_state = v_reset(env_keys, schedule.task(CurriculumState.zeros(), c.num_envs))
        return TrainState(
            params=params,
            opt_state=optimizer.init(params),
            obs_stats=RunningStats.zeros(env.observation_size),
            return_stats=RunningStats.zeros(1),
            running_return=jnp.zeros(c.num_envs),
            env_state=env_state,
            key=k_run,
            iteration=jnp.zeros((), jnp.int32),
            env_steps=jnp.zeros((), jnp.float32),
            curriculum=CurriculumState.zeros(),
        )

    def rollout(ts: TrainState, key: jax.Array):
        def value_of(raw_obs):
            return network.apply(ts.params, normalize(ts.obs_stats, raw_obs), method=ActorCritic.value)

        def step(carry, k):
            env_state, running_return = carry
            obs = normalize(ts.obs_stats, env_state.obs)
            dist, value = network.apply(ts.params, obs)
            action = space.sample(dist, k)
            logp = space.log_prob(dist, action)
            next_state = v_step(env_state, decode(action, env_state))
            if c.bootstrap_truncation:
                final_value = values_where(
                    value_of, next_state.info["final_obs"], next_state.truncation > 0, max_resets
                )
            else:
                final_value = jnp.zeros_like(value)
            reward = next_state.reward
            running_return = running_return * c.gamma * (1.0 - next_state.done) + reward
            tr = Transition(
                obs=obs,
                action=action,
                logp=logp,
                value=value,
                reward=reward,
                done=next_state.done,
                truncation=next_state.truncation,
                final_value=final_value,
                metrics=next_state.metrics,
            )
            return (next_state, running_return), (tr, running_return, env_state.obs)

        keys = jax.random.split(key, c.rollout_length)
        (env_state, running_return), (traj, returns_seen, raw_obs) = jax.lax.scan(
            step, (ts.env_state, ts.running_return), keys
        )
        return env_state, running_return, traj, returns_seen, raw_obs

    def loss_fn(params, mb: Transition, advantages, returns):
        dist, values = network.apply(params, mb.obs)
        terms = losses.ppo_loss_terms(
            space.log_prob(dist, mb.action),
            mb.logp,
            advantages,
            values,
            mb.value,
            returns,
            space.entropy(dist),
            clip_eps=c.clip_eps,
            value_clip_eps=c.value_clip_eps,
            normalize_advantages=c.normalize_advantages,
            per_head=c.ratio == "per_head",
        )
        total = terms["policy_loss"] + c.value_coef * terms["value_loss"] - c.entropy_coef * terms["entropy"]
        return total, terms

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def advantages_of(ts: TrainState, env_state: State, traj: Transition, returns_seen: jax.Array):
        """GAE over the rollout, rewards scaled by the running return std."""
        reward_scale = 1.0
        return_stats = ts.return_stats
        if c.reward_scaling:
            return_stats = return_stats.update(returns_seen[..., None], axis_name)
            reward_scale = 1.0 / return_stats.std[0]
        last_value = network.apply(
            ts.params, normalize(ts.obs_stats, env_state.obs), method=ActorCritic.value
        )
        advantages, returns = losses.gae(
            traj.reward * reward_scale,
            traj.value,
            traj.done,
            traj.truncation,
            traj.final_value,
            last_value,
            c.gamma,
            c.gae_lambda,
        )
        return advantages, returns, return_stats

    def minibatch(carry, mb):
        params, opt_state = carry
        tr, adv, ret = mb
        (_, terms), grads = grad_fn(params, tr, adv, ret)
        if axis_name is not None:
            grads = jax.lax.pmean(grads, axis_name)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        # before clipping: a non-finite norm is the first sign of divergence
        terms = {**terms, "grad_norm": optax.tree.norm(grads)}
        return (optax.apply_updates(params, updates), opt_state), terms

    deal = DEALS[c.shuffle]

    def epoch(batch, carry, k):
        return jax.lax.scan(minibatch, carry, deal(batch, k, c.num_minibatches))

    def fit_metrics(ts, params, terms, traj, returns) -> dict:
        """The loss terms, explained variance, learning rate and a divergence count."""
        explained = 1.0 - jnp.var(returns - traj.value) / (jnp.var(returns) + 1e-8)
        fit = {**{k: v.mean() for k, v in terms.items()}, "explained_variance": explained}
        metrics = fit if axis_name is None else jax.lax.pmean(fit, axis_name)
        metrics["nonfinite_params"] = sum(
            (~jnp.isfinite(p)).sum() for p in jax.tree.leaves(params)
        ).astype(jnp.float32)
        metrics["learning_rate"] = (
            lr(ts.iteration * updates_per_iteration) if callable(lr) else jnp.asarray(lr)
        )
        return metrics

    def one_iteration(ts: TrainState, _):
        key, k_roll, k_perm = jax.random.split(ts.key, 3)
        if schedule is not None:
            # episodes that start from here on are drawn with the schedule's task
            task = schedule.task(ts.curriculum, c.num_envs)
            ts = ts.replace(env_state=ts.env_state.replace(info={**ts.env_state.info, "task": task}))
        env_state, running_return, traj, returns_seen, raw_obs = rollout(ts, own(k_roll))
        advantages, returns, return_stats = advantages_of(ts, env_state, traj, returns_seen)
        (params, opt_state), terms = jax.lax.scan(
            functools.partial(epoch, (traj, advantages, returns)), (ts.params, ts.opt_state),
            jax.random.split(own(k_perm), c.num_epochs),
        )

        obs_stats = ts.obs_stats.update(raw_obs, axis_name) if c.normalize_observations else ts.obs_stats
        metrics = episode_summary(traj.metrics, axis_name)
        cur_state = ts.curriculum
        if schedule is not None:
            cur_state, schedule_metrics = schedule.update(cur_state, metrics)
            metrics.update(schedule_metrics)
        metrics.update(fit_metrics(ts, params, terms, traj, returns))
        steps = c.steps_per_iteration * (1 if axis_name is None else jax.lax.psum(1, axis_name))
        new = TrainState(
            params=params,
            opt_state=opt_state,
            obs_stats=obs_stats,
            return_stats=return_stats,
            running_return=running_return,
            env_state=env_state,
            key=key,
            iteration=ts.iteration + 1,
            env_steps=ts.env_steps + steps,
            curriculum=cur_state,
        )
        metrics["env_steps"] = new.env_steps
        return new, metrics

    def iterate(ts: TrainState, n: int) -> tuple[TrainState, dict]:
        return jax.lax.scan(one_iteration, ts, None, length=n)

    def train(key: jax.Array) -> tuple[TrainState, dict]:
        return iterate(init(key), c.num_iterations)

    def policy(params, obs_stats: RunningStats, obs: jax.Array, key: jax.Array | None = None):
        """The space's actions for raw observations: the mode, or a sample when `key` is given."""
        dist, _ = network.apply(params, normalize(obs_stats, obs))
        return space.mode(dist) if key is None else space.sample(dist, key)

    def act(params, obs_stats: RunningStats, obs: jax.Array, key: jax.Array | None = None,
            env_state: State | None = None) -> jax.Array:
        """Joint commands for raw observations: `decode(policy(...))`."""
        return decode(policy(params, obs_stats, obs, key), env_state)

    return Trainer(config=c, network=network, init=init, iterate=iterate, train=train, policy=policy,
                   decode=decode, act=act)
