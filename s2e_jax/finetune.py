"""``s2e finetune``: RAM + PPO in the MJX sidewalk scenes from an exported BC policy.

    s2e finetune policy=runs/pretrain-<stamp>/policy.msgpack envs=1024 iterations=300
    s2e finetune policy=... mode=decft          # DecFT-RL ablation: RL on the decoder layers
    s2e finetune scratch=true mode=full         # S2E-PPO: all parameters, random init

One jitted function per iteration: rollout scan (horizon) -> GAE -> update scan
(epochs x minibatches). The state (params, optimizer, adaptive lr, PRNG, env states) is
checkpointed for exact resume.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from typing import Any, ClassVar, Literal, NamedTuple

import jax
import jax.numpy as jp
import numpy as np
import optax

from envs import wrappers
from envs.config import TASKS, TRAINING_RENDER_NEAREST, CameraConfig, EnvConfig
from envs.sidewalk import SidewalkEnv
from s2e_jax import distributions as dist
from s2e_jax import ppo
from s2e_jax.config import ConfigError
from s2e_jax.loop import HostLoop, due
from s2e_jax.models.config import GoalMode, ModelConfig, named
from s2e_jax.models.config import check as check_model
from s2e_jax.models.inference import encode_cached, frame_maps, model_obs
from s2e_jax.models.policy import (
    compute_dtype,
    keep_keys,
    key_runs,
    pretrained_encoder,
    with_encoder,
)
from s2e_jax.models.rl import RLPolicy, from_pretrained, trainable_mask
from s2e_jax.parallel import (
    DISTRIBUTED_MOVED,
    DistributedConfig,
    data_mesh,
    shardings,
    start_distributed,
    synced,
)
from s2e_jax.restore import default_anchors, load_any
from s2e_jax.run import RunResult, free_compiled


@dataclasses.dataclass(frozen=True)
class FinetuneConfig:
    MOVED: ClassVar[dict[str, str]] = DISTRIBUTED_MOVED   # config.json of older runs

    name: str = "finetune"
    out_dir: str = "runs"
    policy: str = ""                      # an exported BC policy (s2e export)
    mode: Literal["ram", "decft", "full"] = "ram"
    scratch: bool = False                 # random init (S2E-PPO: with mode=full)
    model: ModelConfig = named("small")   # used only with scratch
    envs: int = 1024
    iterations: int = 300
    spacing: float = 0.25                 # waypoint spacing the policy was trained with (m)
    goal: Literal["point", "image", "both"] = "both"
    # the camera follows the model; the renderer culls to the nearest slots in view
    # (env.camera.render_nearest; 0: every slot, as evaluation)
    env: EnvConfig = EnvConfig(task="both", mode="train",
                               camera=CameraConfig(render_nearest=TRAINING_RENDER_NEAREST))
    ppo: ppo.PPOConfig = ppo.PPOConfig()
    seed: int = 0
    # new layouts, routes and pedestrian starts for the worlds' next restarts (the
    # auto-reset cache) every this many iterations; 0: each world replays its first layout
    refresh_every: int = 1
    checkpoint_every: int = 25
    keep: int = 3
    resume: str = ""
    # stop (with a checkpoint) once the run's wall clock (env setup and compile included)
    # passes this; 0: off
    max_minutes: float = 0.0
    # log sigma of the reinitialised std head (paper: 0, sigma = 1 in normalised waypoint
    # units); lower keeps the sampled trajectories near the BC policy's at the start
    init_log_std: float = 0.0
    # rollout: carry the past frames' pooled visual features from step to step (the CNN sees
    # the current frame and the goal image, 2 images per world instead of k + 2); same
    # policy up to float rounding
    cache_frames: bool = True
    # compute dtype of the policy's transformer and CNN (parameters stay float32; the GMM
    # heads, log-probs and the critic compute in float32): "policy" keeps the export's
    dtype: Literal["policy", "float32", "bfloat16"] = "policy"
    # the attention kernel (model.attention: flax / xla / cudnn / pallas / pallas_block; same
    # parameters, the same maths up to float rounding): "policy" keeps the export's. "auto":
    # pallas_block (ours) on a single GPU, xla elsewhere (Pallas' interpreter is slow; XLA
    # does not partition a Pallas call over several devices). The `small` update alone
    # (minibatch 4096): pallas_block 24.4 against pallas 29.8 ms on an H100 (1.22x); the
    # iteration at 4k worlds on an H200: pallas 20.6k, xla 18.9k, flax 17.8k env-steps/s
    # (BENCHMARKS.md, 2026-12-24)
    attention: Literal["auto", "policy", "flax", "xla", "cudnn", "pallas", "pallas_block"] = "auto"
    # model.cross_attention (the decoder's: project / fold, same parameters) for the rollout
    # and the update; "policy" keeps the export's
    cross_attention: Literal["policy", "project", "fold", "fold_ram"] = "policy"
    # model.attention_bias (keys / outputs: where the key and value biases are added, same
    # parameters and maths) for the rollout and the update; "policy" keeps the export's
    attention_bias: Literal["policy", "keys", "outputs"] = "policy"
    # model.memory_multiple (masked padding tokens, no parameters) for the rollout and the
    # update; 0 keeps the export's
    memory_multiple: int = 0
    # the goal mode is fixed (`goal`), so the memory's key mask is the same for every sample:
    # drop the masked tokens (padding, goal tokens the mode hides) from the memory the rollout
    # stores and the decoder reads, and attend without a mask (the same outputs; the softmax's
    # select and its backward gone, the buffer holds no mask; +12% of the RAM-PPO iteration
    # on an H200). false: the memory and its mask as encoded (needed to pad with
    # memory_multiple)
    static_mask: bool = True
    distributed: DistributedConfig = DistributedConfig()


def presets() -> dict[str, FinetuneConfig]:
    base = FinetuneConfig()
    tiny_model = dataclasses.replace(named("tiny"), num_anchors=4)
    tiny = dataclasses.replace(base, model=tiny_model, scratch=True, mode="full", envs=4,
                               iterations=2,
                               ppo=dataclasses.replace(base.ppo, horizon=4, minibatch=8,
                                                       epochs=1),
                               checkpoint_every=1)
    return {"default": base, "tiny": tiny}


class Setup:
    """Everything an iteration needs, built (and checked) before any compile."""

    def __init__(self, cfg: FinetuneConfig):
        encoder = None
        if cfg.scratch:
            self.model_cfg, anchors, pre = cfg.model, default_anchors(
                cfg.model.num_anchors, cfg.model.horizon), None
            encoder = pretrained_encoder(cfg.model)   # checked before anything compiles
        else:
            if not cfg.policy:
                raise ConfigError("policy: give an exported policy (s2e export RUN), or "
                                  "scratch=true")
            pre, anchors, self.model_cfg, header = load_any(cfg.policy)
            if header["kind"] != "bc":
                raise ConfigError(f"policy: {cfg.policy} is a {header['kind']!r} policy; "
                                  f"finetuning starts from a BC (pretraining) export")
        if cfg.env.split != "train":
            raise ConfigError("env.split: finetuning runs in the train scenes; the held-out "
                              "scenes are reserved for evaluation (NavBench-MJX)")
        if cfg.dtype != "policy":
            self.model_cfg = dataclasses.replace(self.model_cfg, dtype=cfg.dtype)
        # the model's speed options the config overrides (same parameters), checked together
        over = {k: getattr(cfg, k) for k in ("attention", "cross_attention", "attention_bias")
                if getattr(cfg, k) != "policy"}
        if "attention" in over:
            over["attention"] = resolve_attention(cfg.attention)
        if cfg.memory_multiple:
            over["memory_multiple"] = cfg.memory_multiple
        if over:
            self.model_cfg = dataclasses.replace(self.model_cfg, **over)
            check_model(self.model_cfg)
        if cfg.static_mask and cfg.memory_multiple > 1:
            raise ConfigError(f"static_mask (on by default) drops the masked padding tokens "
                              f"that memory_multiple={cfg.memory_multiple} adds: set "
                              f"static_mask=false to pad")
        if cfg.ppo.kl_budget == "per_part" and cfg.ppo.ratio != "factored":
            raise ConfigError("ppo.kl_budget=per_part splits the surrogate into its mode and "
                              "shape parts: set ppo.ratio=factored too")
        m = self.model_cfg
        n = cfg.envs * cfg.ppo.horizon
        if cfg.ppo.minibatches > 0 and n % cfg.ppo.minibatches:
            raise ConfigError(f"ppo.minibatches={cfg.ppo.minibatches} must divide envs x "
                              f"horizon = {n}")
        if cfg.ppo.minibatches <= 0 and n % cfg.ppo.minibatch:
            raise ConfigError(f"ppo.minibatch={cfg.ppo.minibatch} must divide envs x horizon "
                              f"= {n}")
        cam = dataclasses.replace(cfg.env.camera, height=m.image_size, width=m.image_size,
                                  history=m.context)
        self.env_cfg = dataclasses.replace(cfg.env, camera=cam, horizon=m.horizon)
        self.env = wrappers.wrap_for_training(SidewalkEnv(self.env_cfg))
        self.anchors = jp.asarray(anchors)
        self.rl = RLPolicy(m)
        self.mode = cfg.mode
        obs = {k: jp.zeros((1,) + s, jp.uint8 if k in ("frames", "goal_image") else jp.float32)
               for k, s in self.env.observation_shapes().items() if k != "depth"}
        both = jp.array([int(GoalMode.BOTH)])
        params = jax.jit(self.rl.init)(jax.random.PRNGKey(cfg.seed), obs, both,
                                       self.anchors)["params"]
        self.params = with_encoder(params, encoder) if pre is None else from_pretrained(params,
                                                                                          pre)
        if cfg.init_log_std:     # the std head's bias: log sigma of the exploration at init
            head = dict(self.params["std_head"])
            head["bias"] = jp.full_like(head["bias"], cfg.init_log_std)
            self.params = dict(self.params, std_head=head)
        self.mask = trainable_mask(self.params, self.mode, m)
        self.goal_mode = int(GoalMode.parse(cfg.goal))
        # the tokens a fixed goal mode keeps (static_mask); None: the memory and mask as encoded
        self.key_runs = key_runs(self.model_cfg, self.goal_mode) if cfg.static_mask else None


def place(cfg: FinetuneConfig, ts: ppo.TrainState, env_state, devices: int = 0):
    """Shard the worlds over every device (or the first ``devices``; mesh axis ``data``),
    replicate the train state."""
    mesh = data_mesh(devices)
    if cfg.envs % mesh.size:
        raise ConfigError(f"envs={cfg.envs} must be a multiple of the {mesh.size} devices")
    world_sh, repl = shardings(mesh)
    if jax.process_count() == 1:
        put = jax.device_put
    else:   # every process holds the same full state (same seed): each places its shards
        def put(x, sh):
            x = np.asarray(x)
            return jax.make_array_from_callback(x.shape, sh, lambda index: x[index])
    env_state = jax.tree.map(
        lambda x: put(x, world_sh if x.ndim and x.shape[0] == cfg.envs else repl), env_state)
    return jax.tree.map(lambda x: put(x, repl), ts), env_state


def init_train_state(cfg: FinetuneConfig, s: Setup, key: jax.Array) -> ppo.TrainState:
    """The train state at iteration 0: ``s.params``, fresh optimizer state and learning
    rate for the trainable leaves, rng ``key``."""
    train, _, _ = ppo.split(s.params, s.mask)
    opt_state, lr = ppo.init_optimizer(cfg.ppo, train)
    return ppo.TrainState(params=s.params, opt_state=opt_state, lr=lr, rng=key,
                          iteration=jp.zeros((), jp.int32))


def init_state(cfg: FinetuneConfig, s: Setup):
    key, k_env = jax.random.split(jax.random.PRNGKey(cfg.seed + 1))
    env_state = jax.jit(s.env.reset)(jax.random.split(k_env, cfg.envs))
    return init_train_state(cfg, s, key), env_state


class Action(NamedTuple):
    """One sampled action of every world and what the PPO update needs of it."""
    waypoints: jax.Array     # [B, T, 2] metres, robot frame (what the env steps with)
    stored: Any              # encoder memory [B, L, d] (RAM, DecFT) or the model input (full)
    mask: jax.Array | None   # [B, L] bool, the memory's key mask (None: static_mask)
    mode: jax.Array          # [B] int, the sampled mixture component
    shape: jax.Array         # [B, T, 2] normalised trajectory shape of that component
    logp: jax.Array          # [B] joint log-prob of (mode, shape)
    log_q: jax.Array         # [B] log weight of the mode
    value: jax.Array         # [B] critic


def resolve_attention(name: str) -> str:
    """``FinetuneConfig.attention`` -> the model's kernel: ``auto`` is our one-tile Pallas
    kernel (``pallas_block``) on a single GPU and XLA's elsewhere (several devices too: XLA's
    partitioner does not split a Pallas call over the sharded worlds, it would gather every
    operand onto each device, jax-ml/jax#19748); any other name is itself."""
    if name != "auto":
        return name
    single_gpu = jax.default_backend() == "gpu" and jax.device_count() == 1
    return "pallas_block" if single_gpu else "xla"


def compute_memory(s: Setup, memory: jax.Array) -> jax.Array:
    """The encoder memory ``[B, L, d]`` in the policy's compute dtype: every attention that
    reads it casts it so anyway, so in bf16 the rollout buffer halves and the decoder's outputs
    do not change (only the critic's pooled context sees the rounding, in rollout and update
    alike)."""
    return memory.astype(compute_dtype(s.model_cfg))


def static_keys(s: Setup, memory: jax.Array, kmask: jax.Array):
    """``(memory, kmask)`` as encoded, or with ``static_mask`` only the kept tokens and no
    mask (``models.policy.keep_keys``)."""
    if s.key_runs is None:
        return memory, kmask
    return keep_keys(memory, s.key_runs), None


def _act(s: Setup, params, o, memory, kmask, key, cfg: FinetuneConfig) -> Action:
    """Model input ``o`` and its encoder memory -> the ``Action`` sampled from the GMM;
    ``stored`` is the encoder memory (RAM, DecFT) or the model input (full: the update
    re-encodes it)."""
    memory, kmask = static_keys(s, memory, kmask)
    memory = compute_memory(s, memory)
    gmm, scale, value = s.rl.apply({"params": params}, memory, kmask, s.anchors,
                                   method=RLPolicy.heads)
    shape, mode = dist.sample(gmm, key)
    logp = ppo.joint_log_prob(gmm, mode, shape)
    sc = jp.take_along_axis(scale, mode[:, None], -1)[:, 0]
    stored = o if s.mode == "full" else jax.lax.stop_gradient(memory)
    return Action(shape * sc[:, None, None] * cfg.spacing, stored, kmask, mode, shape, logp,
                  ppo.mode_log_weight(gmm, mode), value)


def _policy(s: Setup, params, obs, key, cfg: FinetuneConfig):
    """Full encode of the observation -> ``_act``'s outputs."""
    b = obs["frames"].shape[0]
    o = model_obs(obs, cfg.spacing)
    memory, kmask = s.rl.apply({"params": params}, o, jp.full((b,), s.goal_mode),
                               method=RLPolicy.encode)
    return _act(s, params, o, memory, kmask, key, cfg)


def past_features(s: Setup, params, obs):
    """Pooled features of the past frames of ``obs`` ``[B, k, C]`` (the rollout's cache)."""
    k = s.model_cfg.context
    return frame_maps(s.rl, {"params": params}, obs["frames"][:, :k]).mean((2, 3))


def _policy_cached(s: Setup, params, obs, past, fresh, key, cfg: FinetuneConfig):
    """``_policy`` with the past frames' pooled features ``past [B, k, C]`` carried from the
    previous steps (``inference.encode_cached``): the CNN runs on the current frame and the
    goal image only (re-encoded each step: a world that restarts gets a new goal); ``fresh``
    marks the worlds that just restarted. Returns ``_act``'s outputs and the next past."""
    b = obs["frames"].shape[0]
    v = {"params": params}
    f = frame_maps(s.rl, v, jp.stack([obs["frames"][:, -1], obs["goal_image"]], 1))
    o = model_obs(obs, cfg.spacing)
    memory, kmask, nxt_past = encode_cached(s.rl, v, past, f[:, 0], f[:, 1], o["goal_point"],
                                            jp.full((b,), s.goal_mode), fresh)
    return _act(s, params, o, memory, kmask, key, cfg), nxt_past


def rollout(cfg: FinetuneConfig, s: Setup, ts: ppo.TrainState, env_state):
    """``ppo.horizon`` steps in every world, then GAE -> (env state, (trajectory, advantages,
    returns) flattened to ``[envs x horizon, ...]``, per-step infos ``[T]``, next rng)."""
    pc = cfg.ppo
    key, k_roll, k_perm = jax.random.split(ts.rng, 3)

    def step(carry, k):
        es, past, fresh = carry
        if cfg.cache_frames:
            out, past = _policy_cached(s, ts.params, es.obs, past, fresh, k, cfg)
        else:
            out = _policy(s, ts.params, es.obs, k, cfg)
        nxt = s.env.step(es, out.waypoints)
        tr = ppo.Transition(memory=out.stored, mask=out.mask, mode=out.mode, shape=out.shape,
                            logp=out.logp, value=out.value, reward=nxt.reward * pc.reward_scale,
                            done=nxt.done, truncation=nxt.info["truncation"], log_q=out.log_q)
        fin = nxt.info["final_metrics"]
        info = {"reward/total": nxt.reward.mean(), "episodes": nxt.done.sum(),
                **{k: (v * nxt.done).sum() for k, v in fin.items() if k.startswith("episode/")},
                **{k: v.mean() for k, v in nxt.metrics.items() if k.startswith("reward/")}}
        if cfg.env.task == "mixed":     # finished episodes and successes per task
            for t, name in enumerate(TASKS):
                sel = nxt.done * (fin["task"] == t)
                info[f"task_episodes/{name}"] = sel.sum()
                info[f"task_success/{name}"] = (fin["episode/success"] * sel).sum()
        return (nxt, past, nxt.done > 0), (tr, info)

    b = cfg.envs
    past0 = (past_features(s, ts.params, env_state.obs) if cfg.cache_frames
             else jp.zeros((b, 0)))
    (env_state, _, _), (traj, infos) = jax.lax.scan(
        step, (env_state, past0, jp.zeros((b,), bool)), jax.random.split(k_roll, pc.horizon))
    bootstrap = _policy(s, ts.params, env_state.obs, k_roll, cfg).value
    adv, returns = ppo.gae(traj.reward, traj.value, bootstrap, traj.done, traj.truncation,
                           pc.gamma, pc.gae_lambda)
    infos["ppo/advantage_std"] = adv.std()
    n = cfg.envs * pc.horizon
    flat = jax.tree.map(lambda x: x.reshape((n,) + x.shape[2:]), (traj, adv, returns))
    return env_state, flat, infos, (key, k_perm)


def update(cfg: FinetuneConfig, s: Setup, ts: ppo.TrainState, flat, k_perm):
    """Epochs x minibatches of PPO updates (one ``lax.scan``) -> (train, opt, lr, metrics)."""
    pc = cfg.ppo
    n = cfg.envs * pc.horizon
    mb_size = ppo.minibatch_size(pc, cfg.envs)
    perms = jax.vmap(lambda k: jax.random.permutation(k, n))(jax.random.split(k_perm,
                                                                             pc.epochs))
    idx = perms.reshape(pc.epochs * (n // mb_size), mb_size)
    train0, frozen, treedef = ppo.split(ts.params, s.mask)
    # which trainable leaves are the critic's (for the gradient-norm diagnostics)
    with_path = jax.tree_util.tree_flatten_with_path(ts.params)[0]
    critic = [getattr(path[0], "key", None) == "value"
              for (path, _), f in zip(with_path, jax.tree.leaves(s.mask), strict=True) if f]

    def loss_fn(train, mb):
        params = ppo.merge(train, frozen, s.mask, treedef)
        tr, a, r = mb
        if s.mode == "full":
            goal = jp.full((tr.mode.shape[0],), s.goal_mode)
            memory, kmask = static_keys(s, *s.rl.apply({"params": params}, tr.memory, goal,
                                                       method=RLPolicy.encode))
            memory = compute_memory(s, memory)
        else:
            memory, kmask = tr.memory, tr.mask
        gmm, _, value = s.rl.apply({"params": params}, memory, kmask, s.anchors,
                                   method=RLPolicy.heads)
        return ppo.ppo_loss(gmm, value, tr, a, r, pc, parts=per_part)

    per_part = pc.kl_budget == "per_part"
    if per_part:   # [rest, mode] losses -> every leaf's gradient as [2, ...]
        def loss_and_grads(train, mb):
            def parts_and_aux(t):
                parts, m = loss_fn(t, mb)
                return parts, (parts, m)

            grads, (parts, m) = jax.jacrev(parts_and_aux, has_aux=True)(train)
            return (parts.sum(), {**m, "ppo/policy_loss_mode": parts[1]}), grads
    else:
        loss_and_grads = jax.value_and_grad(loss_fn, has_aux=True)

    def body(carry, ix):
        train, opt_state, lr = carry
        mb = jax.tree.map(lambda x: x[ix], flat)
        (loss, m), grads = loss_and_grads(train, mb)
        total = [g.sum(0) for g in grads] if per_part else grads
        pairs = list(zip(total, critic, strict=True))
        m["ppo/grad_norm_value"] = optax.global_norm([g for g, c in pairs if c])
        m["ppo/grad_norm_policy"] = optax.global_norm([g for g, c in pairs if not c])
        new_train, new_opt, new_lr = ppo.apply_update(train, grads, opt_state, lr, m, pc)
        # a minibatch with a non-finite loss or gradient is skipped (parameters, moments and
        # learning rate kept) and counted
        ok = jp.isfinite(loss) & jp.all(jp.stack([jp.isfinite(g).all() for g in grads]))
        keep = lambda new, old: jax.tree.map(lambda a, b: jp.where(ok, a, b), new, old)  # noqa: E731
        train, opt_state = keep(new_train, train), keep(new_opt, opt_state)
        lr = jp.where(ok, new_lr, lr)
        m["ppo/loss"], m["ppo/lr"] = loss, lr[0] if per_part else lr
        if per_part:
            m["ppo/lr_mode"] = lr[1]
        m = {k: jp.where(ok, v, 0.0) for k, v in m.items()}
        m["ppo/ok"] = ok.astype(jp.float32)
        return (train, opt_state, lr), m

    (train, opt_state, lr), ms = jax.lax.scan(body, (train0, ts.opt_state, ts.lr), idx)
    params = ppo.merge(train, frozen, s.mask, treedef)
    n_ok = ms["ppo/ok"].sum()
    metrics = {k: v.sum() / jp.maximum(n_ok, 1.0) for k, v in ms.items() if k != "ppo/ok"}
    metrics["ppo/skipped_updates"] = ms["ppo/ok"].shape[0] - n_ok   # of this iteration
    return params, opt_state, lr, metrics


def refresh_layouts(cfg: FinetuneConfig, s: Setup, ts: ppo.TrainState, env_state):
    """Every ``cfg.refresh_every`` iterations, new cached resets for the worlds' next restarts
    (new layouts, routes, pedestrian starts), drawn from ``(seed, iteration)``."""
    if cfg.refresh_every <= 0:
        return env_state

    def fresh(es):
        key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed + 2), ts.iteration)
        return wrappers.refresh_resets(es, s.env.reset(jax.random.split(key, cfg.envs)))

    if cfg.refresh_every == 1:
        return fresh(env_state)
    return jax.lax.cond(ts.iteration % cfg.refresh_every == 0, fresh, lambda es: es, env_state)


def iteration(cfg: FinetuneConfig, s: Setup, ts: ppo.TrainState, env_state):
    """One PPO iteration: layout refresh, ``rollout``, GAE, ``update``.

    Args:
        cfg: the run's config; s: its ``Setup`` (env, model, frozen mask, anchors).
        ts: the train state (parameters, optimiser, lr, rng, iteration).
        env_state: every world's state, batched ``[envs, ...]``.

    Returns:
        ``(train state, env state, metrics)``: ``ppo/*``, ``reward/*``, ``episode/*`` means.
    """
    env_state = refresh_layouts(cfg, s, ts, env_state)
    env_state, flat, infos, (key, k_perm) = rollout(cfg, s, ts, env_state)
    params, opt_state, lr, metrics = update(cfg, s, ts, flat, k_perm)
    episodes = jp.maximum(infos["episodes"].sum(), 1.0)
    metrics.update({k: v.mean() for k, v in infos.items() if k.startswith("reward/")})
    metrics.update({k: v.sum() / episodes for k, v in infos.items()
                    if k.startswith("episode/")})
    metrics["episodes"] = infos["episodes"].sum()
    for name in TASKS if cfg.env.task == "mixed" else ():
        n_task = infos[f"task_episodes/{name}"].sum()
        metrics[f"episodes_{name}"] = n_task
        metrics[f"episode/success_{name}"] = (infos[f"task_success/{name}"].sum()
                                              / jp.maximum(n_task, 1.0))
    metrics["ppo/advantage_std"] = infos["ppo/advantage_std"]
    metrics["layouts_seen"] = env_state.info["layouts"].sum()   # distinct layouts played
    metrics["nan_resets"] = env_state.info["nan_resets"].sum()    # worlds reset on NaN physics
    ts = ppo.TrainState(params=params, opt_state=opt_state, lr=lr, rng=key,
                        iteration=ts.iteration + 1)
    return ts, env_state, metrics


def jit_iteration(cfg: FinetuneConfig, s: Setup, ts: ppo.TrainState, env_state):
    """``iteration`` jitted for placed ``ts``, ``env_state``: the outputs keep the inputs'
    placement (worlds sharded, train state and metrics replicated), so the next call takes
    them as they are. No donation: the auto-reset cache aliases buffers of the env state."""
    shard_of = lambda tree: jax.tree.map(lambda x: x.sharding, tree)   # noqa: E731
    return jax.jit(lambda t, e: iteration(cfg, s, t, e),
                   out_shardings=(shard_of(ts), shard_of(env_state), ts.lr.sharding))


def run(cfg: FinetuneConfig) -> RunResult:
    """``s2e finetune`` -> the run folder and its last metrics."""
    free_compiled()                  # lower as a fresh process does (its cache entries)
    t0 = time.monotonic()            # wall_s / max_minutes: the whole run, setup included
    start_distributed(cfg.distributed)
    # several processes: each builds the same full setup on its own first device, then
    # `place` spreads the worlds over every process's devices
    local = (contextlib.nullcontext() if jax.process_count() == 1
             else jax.default_device(jax.local_devices()[0]))
    with local:
        s = Setup(cfg)
        ts, env_state = init_state(cfg, s)
    ts, env_state = place(cfg, ts, env_state)
    last: dict[str, float] = {}
    with HostLoop(cfg, "finetune", "iteration") as loop:
        r = loop.restore({"train": ts, "env": env_state})
        if r is not None:
            ts, env_state = r.state["train"], r.state["env"]
        loop.confirm()
        it_fn = synced(jit_iteration(cfg, s, ts, env_state), "finetune/iteration")
        start = int(ts.iteration)
        for _ in loop.steps(start, cfg.iterations):
            ts, env_state, metrics = it_fn(ts, env_state)
            i = int(ts.iteration)
            metrics = jax.device_get(metrics)
            metrics["env_steps"] = i * cfg.envs * cfg.ppo.horizon
            metrics["wall_s"] = time.monotonic() - t0
            last = loop.log(i, metrics)
            updates = cfg.ppo.epochs * (cfg.envs * cfg.ppo.horizon
                                        // ppo.minibatch_size(cfg.ppo, cfg.envs))
            if last["ppo/skipped_updates"] >= updates or not math.isfinite(last["ppo/loss"]):
                raise FloatingPointError(f"every PPO update of iteration {i} had a non-finite "
                                         f"loss or gradient; last checkpoint: "
                                         f"{loop.ckpt.latest_step()}")
            why = loop.stop_reason(metrics["wall_s"])   # all processes stop together
            if due(i, cfg.checkpoint_every, i == cfg.iterations or bool(why)):
                loop.save(i, {"train": ts, "env": env_state})
            if why:
                print(f"finetune: {why} at iteration {i}; checkpoint saved")
                break
        return loop.result(last)
