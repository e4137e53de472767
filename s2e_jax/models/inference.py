"""The one inference function: ``policy(obs, rng) -> waypoints`` (metres, robot frame).

Shared by closed-loop evaluation, RL and export. ``obs`` is the env's observation (batched):
``frames [B, k+1, H, W, 3] uint8``, ``goal_point [B, 2]`` in metres, ``goal_image``. The goal
point is normalised by the training data's waypoint ``spacing``; the output is the most likely
(or a sampled) trajectory shape times its mode's velocity scale times the spacing.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jp

from s2e_jax import distributions as dist
from s2e_jax import losses
from s2e_jax.models.config import GoalMode, ModelConfig
from s2e_jax.models.policy import S2EPolicy
from s2e_jax.models.rl import RLPolicy, ram_off

RL_MODES = ("policy", "base")


def model_obs(obs: dict, spacing: float) -> dict:
    """Env observation (goal point in metres) -> model input (goal point / spacing)."""
    return dict(frames=obs["frames"], goal_image=obs["goal_image"],
                goal_point=obs["goal_point"] / spacing)


def gmm_action(gmm: dist.GMM, scale: jax.Array, rng: jax.Array, sample):
    """(normalised waypoints [B, T, 2] = shape x the mode's scale, mode [B]). ``sample``:
    a Python bool, or a traced bool scalar (one program acts both ways; both are computed)."""
    def best():
        return dist.most_likely(gmm), jp.argmax(gmm.logits, -1)

    if isinstance(sample, bool):
        shape, mode = dist.sample(gmm, rng) if sample else best()
    else:
        shape, mode = jax.tree.map(lambda a, b: jp.where(sample, a, b),
                                   dist.sample(gmm, rng), best())
    sc = jp.take_along_axis(scale, mode[:, None], -1)
    return shape * sc[:, :, None], mode


def _bc_action(cfg: ModelConfig, out: dict, anchors, rng, sample: bool):
    """Normalised waypoints ``[B, T, 2]`` from the last decoder layer of ``S2EPolicy``."""
    if cfg.variant == "discrete":
        traj, probs = losses.predicted_trajectories(out, anchors, "discrete")
        best = jp.argmax(probs, -1)
        return jp.take_along_axis(traj, best[:, None, None, None], 1)[:, 0]
    return gmm_action(losses.layer_gmm(out, -1), out["scale"][-1], rng, sample)[0]


def policy_module(cfg: ModelConfig, kind: str = "bc"):
    """The flax module of a ``bc`` (``S2EPolicy``) or ``rl`` (``RLPolicy``) policy."""
    return RLPolicy(cfg) if kind == "rl" else S2EPolicy(cfg)


def frame_maps(model, variables, images: jax.Array) -> jax.Array:
    """``images [B, n, H, W, 3]`` uint8 -> CNN feature maps ``[B, n, h, w, C]`` float32."""
    f = model.apply(variables, images.reshape((-1,) + images.shape[2:]),
                    method=type(model).frame_features)
    return f.reshape(images.shape[:2] + f.shape[1:])


def encode_cached(model, variables, past, now_map, goal_map, goal_point, goal_mode,
                  fresh=None):
    """One step of the feature cache shared by the RL rollout, closed-loop evaluation and
    the ``cache=features`` export: the encoder from the past frames' pooled features.

    Args:
        model, variables: an ``S2EPolicy`` or ``RLPolicy`` and its variables.
        past: ``[B, k, C]`` the last k frames' pooled features, oldest first.
        now_map, goal_map: feature maps ``[B, h, w, C]`` of the current frame and goal image.
        goal_point: ``[B, 2]`` normalised by the spacing; goal_mode: ``[B]`` int.
        fresh: optional ``[B]`` bool, worlds whose episode just began: their history is the
            first frame k + 1 times (the env's reset), so their past is the frame's feature.

    Returns:
        ``(memory [B, L, d], mask [B, L], next past [B, k, C])``; the next past drops the
        oldest feature and appends the current frame's (the env's history shift).
    """
    now = now_map.mean((1, 2))                                              # [B, C]
    if fresh is not None:
        past = jp.where(fresh[:, None, None], jp.broadcast_to(now[:, None], past.shape), past)
    memory, mask = model.apply(variables, past, now_map, goal_map, goal_point, goal_mode,
                               method=type(model).encode_features)
    return memory, mask, jp.concatenate([past[:, 1:], now[:, None]], 1)


def make_policy(cfg: ModelConfig, params, anchors: jax.Array, *, spacing: float = 0.25,
                goal: str = "both", sample: bool = False) -> Callable:
    """A BC policy as a function of the env's observation.

    Args:
        cfg, params, anchors: the model config, its parameters and anchors ``[M, 2]``.
        spacing: the training data's waypoint spacing in metres.
        goal: which goal the policy sees, ``GoalMode`` by name.
        sample: draw from the mixture instead of the most likely trajectory.

    Returns:
        ``policy(obs, rng) -> waypoints [B, T, 2]`` in metres, robot frame; ``obs`` holds
        ``frames [B, k+1, H, W, 3]`` uint8, ``goal_point [B, 2]`` metres, ``goal_image``.
    """
    goal_mode = int(GoalMode.parse(goal))
    model = S2EPolicy(cfg)
    anchors = jp.asarray(anchors)

    def policy(obs, rng):
        b = obs["frames"].shape[0]
        out = model.apply({"params": params}, model_obs(obs, spacing), anchors,
                          jp.full((b,), goal_mode))
        return _bc_action(cfg, out, anchors, rng, sample) * spacing

    return policy


def make_cached_policy(cfg: ModelConfig, params, anchors: jax.Array, *, kind: str = "bc",
                       spacing: float = 0.25, goal: str = "both", sample: bool = False,
                       goal_changes: bool = False, modes: str = "policy"):
    """The policy of ``make_policy`` (``kind="bc"``) or ``make_rl_policy`` (``"rl"``) as
    ``(start(obs) -> cache, step(obs, cache, rng) -> (waypoints [B, T, 2], cache))`` for one
    episode: the CNN sees the current frame only; the past frames' pooled features
    ``[B, k, C]`` and the goal image's feature map come from the cache (``goal_changes``: an
    env whose goal image changes within the episode, e.g. ``route_goals``; the goal image is
    encoded every step beside the frame). Same actions as the stateless policy while the env
    shifts its frame history by one per step. ``modes="base"`` (RL only): the mode weights of
    the frozen pretrained base, the finetuned trajectories (:func:`rl_heads`)."""
    goal_mode = int(GoalMode.parse(goal))
    model = policy_module(cfg, kind)
    variables = {"params": params}
    check_modes(kind, modes)
    anchors = jp.asarray(anchors)
    k = cfg.context

    def start(obs):
        f = frame_maps(model, variables,
                       jp.concatenate([obs["frames"][:, :k], obs["goal_image"][:, None]], 1))
        return dict(past=f[:, :k].mean((2, 3)), goal=f[:, k])

    def step(obs, cache, rng):
        if goal_changes:
            f = frame_maps(model, variables, jp.stack([obs["frames"][:, -1], obs["goal_image"]],
                                                      1))
            now, goal_map = f[:, 0], f[:, 1]
        else:
            now = frame_maps(model, variables, obs["frames"][:, -1:])[:, 0]  # [B, h, w, C]
            goal_map = cache["goal"]
        o = model_obs(obs, spacing)
        b = now.shape[0]
        memory, mask, past = encode_cached(model, variables, cache["past"], now, goal_map,
                                           o["goal_point"], jp.full((b,), goal_mode))
        if kind == "rl":
            gmm, scale = rl_heads(model, params, memory, mask, anchors, modes)
            wp = gmm_action(gmm, scale, rng, sample)[0]
        else:
            out, _ = model.apply(variables, memory, mask, anchors, method=S2EPolicy.decode)
            wp = _bc_action(cfg, out, anchors, rng, sample)
        return wp * spacing, dict(cache, past=past)

    return start, step


def check_modes(kind: str, modes: str) -> None:
    """``modes`` is one of ``RL_MODES``; ``"base"`` needs an RL policy."""
    if modes not in RL_MODES:
        raise ValueError(f"rl_modes: unknown value {modes!r} (known: {', '.join(RL_MODES)})")
    if modes == "base" and kind != "rl":
        raise ValueError(f"rl_modes=base needs an RL policy, not kind {kind!r}")


def rl_heads(model: RLPolicy, params, memory, mask, anchors, modes: str = "policy"):
    """``(GMM [B], scale [B, M])`` of an RL policy's last decoder layer on the encoder
    ``memory [B, L, d]``; ``modes="base"``: with the mode logits of the frozen pretrained
    policy (every RAM gate off; one more decoder pass), so RL refines the trajectories but
    leaves the choice among them to BC."""
    gmm, scale, _ = model.apply({"params": params}, memory, mask, anchors,
                                method=RLPolicy.heads)
    if modes == "base":
        gmm0, _, _ = model.apply({"params": ram_off(params)}, memory, mask, anchors,
                                 method=RLPolicy.heads)
        gmm = gmm.replace(logits=gmm0.logits)
    return gmm, scale


def make_mixture(cfg: ModelConfig, params, anchors: jax.Array, *, kind: str = "bc",
                 spacing: float = 0.25, goal: str = "both", modes: str = "policy") -> Callable:
    """``mixture(obs) -> (GMM [B], scale [B, M])``: the last decoder layer's mixture over
    normalised trajectory shapes of a BC (``kind="bc"``, GMM variants) or RL policy (its
    finetuned std, rho = 0; ``modes`` as in :func:`rl_heads`), for analysis; waypoints =
    shape x scale x spacing."""
    goal_mode = int(GoalMode.parse(goal))
    anchors = jp.asarray(anchors)
    check_modes(kind, modes)

    def mixture(obs):
        b = obs["frames"].shape[0]
        gm = jp.full((b,), goal_mode)
        if kind == "rl":
            model = RLPolicy(cfg)
            memory, mask = model.apply({"params": params}, model_obs(obs, spacing), gm,
                                       method=RLPolicy.encode)
            return rl_heads(model, params, memory, mask, anchors, modes)
        out = S2EPolicy(cfg).apply({"params": params}, model_obs(obs, spacing), anchors, gm)
        return losses.layer_gmm(out, -1), out["scale"][-1]

    return mixture


def env_controller(policy, env_cfg, model_cfg: ModelConfig, speed: float = 1.0):
    """An ``envs.expert.Controller`` running a policy on one world's observation: a
    stateless ``policy(obs, rng)``, or ``(start, step)`` of ``make_cached_policy`` (the cache
    is the controller's carry, started at the episode's first observation). ``speed``
    scales the waypoints ``[T, 2]`` (robot frame) handed to the tracker: under the PD
    controller (``envs.sidewalk.pd_control``) the forward speed x ``speed`` and the same turn
    rate (a diagnostic; 1 = as the policy predicts)."""
    # lazy: the deploy runtime loads policies through this module without the simulator
    from envs.expert import Controller

    cam = env_cfg.camera
    if cam.history != model_cfg.context or cam.height != model_cfg.image_size \
            or cam.width != model_cfg.image_size:
        raise ValueError(
            f"env camera {cam.height}x{cam.width} with history {cam.history} does not match "
            f"the model (image_size={model_cfg.image_size}, context={model_cfg.context})")

    def batch1(state):
        return jax.tree.map(lambda x: x[None], state.obs)

    def key(state):
        return jax.random.fold_in(state.info["rng"], state.info["steps"])

    if isinstance(policy, tuple):
        start, step = policy

        def init(env, state):
            return jax.tree.map(lambda x: x[0], start(batch1(state)))

        def act_cached(env, state, cache):
            cache1 = jax.tree.map(lambda x: x[None], cache)
            wp, nxt = step(batch1(state), cache1, key(state))
            return wp[0] * speed if speed != 1.0 else wp[0], jax.tree.map(lambda x: x[0], nxt)

        return Controller(init, act_cached, carries=True)

    def act(env, state, _):
        wp = policy(batch1(state), key(state))[0]
        return wp * speed if speed != 1.0 else wp

    return Controller(lambda env, state: jp.zeros(()), act)


def make_rl_policy(cfg: ModelConfig, rl_params, anchors: jax.Array, *, spacing: float = 0.25,
                   goal: str = "both", sample: bool = False, modes: str = "policy") -> Callable:
    """``policy(obs, rng)`` of a RAM + PPO finetuned policy (``s2e_jax.models.rl``);
    ``modes`` as in :func:`rl_heads`."""
    mixture = make_mixture(cfg, rl_params, anchors, kind="rl", spacing=spacing, goal=goal,
                           modes=modes)

    def policy(obs, rng):
        return gmm_action(*mixture(obs), rng, sample)[0] * spacing

    return policy


EXPORT_INPUTS = ("frames", "goal_point", "goal_image", "goal_mode")
EXPORT_OUTPUTS = ("waypoints", "mode_weights", "velocity_scale")
CACHED_INPUTS = ("frame", "past_features", "goal_point", "goal_map", "goal_mode")
CACHED_OUTPUTS = EXPORT_OUTPUTS + ("frame_feature", "frame_map")


def _f32(x):
    return x.astype(jp.float32) if x.dtype == jp.float16 else x


def _export_outputs(cfg: ModelConfig, model, variables, memory, mask, anchors, kind: str,
                    spacing: float):
    """Encoder ``memory [B, N, d]`` + ``mask [B, N]`` -> the exported outputs
    ``(waypoints [B, M, T, 2] metres, mode_weights [B, M], velocity_scale [B, M])``."""
    if kind == "rl":
        gmm, scale, _ = model.apply(variables, memory, mask, anchors, method=RLPolicy.heads)
        traj = gmm.mean * scale[..., None, None]
        probs = jax.nn.softmax(gmm.logits, -1)
    else:
        out, _ = model.apply(variables, memory, mask, anchors, method=S2EPolicy.decode)
        traj, probs = losses.predicted_trajectories(out, anchors, cfg.variant)
        scale = out["scale"][-1]
    return (traj * spacing).astype(jp.float32), probs.astype(jp.float32), \
        scale.astype(jp.float32)


def make_export_fn(cfg: ModelConfig, params, anchors, *, kind: str = "bc",
                   spacing: float = 0.25) -> Callable:
    """The exported program (``s2e export format=stablehlo|onnx``), a pure function of arrays:
    ``(frames [B, k+1, H, W, 3] uint8, goal_point [B, 2] metres, goal_image [B, H, W, 3]
    uint8, goal_mode [B] int32) -> (waypoints [B, M, T, 2] metres, mode_weights [B, M],
    velocity_scale [B, M])``: every mode's trajectory (shape x its velocity scale x spacing),
    the mixture weights (softmax of the last decoder layer's logits) and the per-mode
    normalised velocity scale. The deterministic action of ``make_policy`` /
    ``make_rl_policy`` is ``waypoints[b, argmax(mode_weights[b])]``. ``params`` may hold
    float16 leaves (an fp16 export): they are cast to float32 inside the program."""
    anchors = jp.asarray(anchors, jp.float32)
    model = policy_module(cfg, kind)

    @jax.jit
    def apply(p, frames, goal_point, goal_image, goal_mode):
        v = {"params": jax.tree.map(_f32, p)}   # staged: an fp16 export keeps fp16 constants
        obs = model_obs(dict(frames=frames, goal_image=goal_image,
                             goal_point=goal_point.astype(jp.float32)), spacing)
        memory, mask = model.apply(v, obs, goal_mode.astype(jp.int32),
                                   method=type(model).encode)
        return _export_outputs(cfg, model, v, memory, mask, anchors, kind, spacing)

    def fn(frames, goal_point, goal_image, goal_mode):
        return apply(params, frames, goal_point, goal_image, goal_mode)

    return fn


def make_cached_export_fn(cfg: ModelConfig, params, anchors, *, kind: str = "bc",
                          spacing: float = 0.25) -> Callable:
    """The feature-cached exported program (``s2e export ... cache=features``): the CNN sees
    the current frame only; the past frames come as pooled features and the goal image as
    its feature map.

    ``(frame [B, H, W, 3] uint8, past_features [B, k, C] float32 (the last k frames' pooled
    ``frame_feature``, oldest first), goal_point [B, 2] metres, goal_map [B, h, w, C] float32
    (the goal image's ``frame_map``), goal_mode [B] int32) -> (waypoints [B, M, T, 2] metres,
    mode_weights [B, M], velocity_scale [B, M], frame_feature [B, C] float32, frame_map
    [B, h, w, C] float32)``: the outputs of ``make_export_fn`` for ``frames`` = those k frames
    + ``frame`` and that goal image, ``frame``'s CNN feature map (``frame_features(.)``; a goal
    image's ``goal_map`` is the ``frame_map`` of a call with it as ``frame``) and its pooled
    feature (``frame_map.mean((1, 2))``) to push into the history. ``frame_feature`` and
    ``frame_map`` depend on ``frame`` only, not on ``past_features`` or ``goal_map``. fp16
    ``params`` as in ``make_export_fn``."""
    anchors = jp.asarray(anchors, jp.float32)
    model = policy_module(cfg, kind)

    @jax.jit
    def apply(p, frame, past_features, goal_point, goal_map, goal_mode):
        v = {"params": jax.tree.map(_f32, p)}   # staged: an fp16 export keeps fp16 constants
        now = frame_maps(model, v, frame[:, None])[:, 0]                    # [B, h, w, C]
        memory, mask, past = encode_cached(model, v, past_features.astype(jp.float32), now,
                                           goal_map.astype(jp.float32),
                                           goal_point.astype(jp.float32) / spacing,
                                           goal_mode.astype(jp.int32))
        return _export_outputs(cfg, model, v, memory, mask, anchors, kind, spacing) + (
            past[:, -1], now)

    def fn(frame, past_features, goal_point, goal_map, goal_mode):
        return apply(params, frame, past_features, goal_point, goal_map, goal_mode)

    return fn


def make_frame_maps(cfg: ModelConfig, params, *, kind: str = "bc") -> Callable:
    """``maps(images [..., H, W, 3] uint8) -> [..., h, w, C]`` float32: each image's CNN
    feature map (``frame_features``), the ``goal_map`` ``make_cached_export_fn`` takes."""
    model = policy_module(cfg, kind)

    @jax.jit
    def maps(images):
        lead = images.shape[:-3]
        f = frame_maps(model, {"params": params}, images.reshape((-1, 1) + images.shape[-3:]))
        return f.reshape(lead + f.shape[2:])

    return maps

