"""The AGDM pretraining loss and the offline metrics (minADE, mAP).

Targets: ``waypoints [B, T, 2]`` (robot frame / spacing) and ``velocity_scale [B]`` (mean
step norm). The model predicts the trajectory *shape* ``s = w / max(v, V_MIN)`` as a GMM and
the scale ``v`` per mode. The assigned mode ``h`` is the one whose anchor (an end point in the
shape space) is closest to the ground-truth shape's end point. Per decoder layer (dense
supervision)::

    L_nll = -log N_h(s) - log q_h          (S2E-BC; S2E-BC-Single has M = 1)
    L_cls = -log q_h                       (S2E-Discrete: classification over anchors only)
    L_reg = (v_h - v)^2                    (every variant)

and the loss is their mean over layers and batch; ``cls_weight`` (default 1, the paper's
loss) multiplies ``L_cls`` in the sum: in the shared encoder the 20-dimensional NLL's
gradient is 10-500x the classification's, which leaves the mode choice (swerve or not) to
the few parameters of the score head.
"""

from __future__ import annotations

import jax
import jax.numpy as jp
import numpy as np

from s2e_jax import distributions as dist

V_MIN = 0.1


def target_shape(waypoints: jax.Array, scale: jax.Array) -> jax.Array:
    """``[B, T, 2]`` normalised waypoints / velocity scale."""
    return waypoints / jp.maximum(scale, V_MIN)[:, None, None]


def assign_modes(anchors: jax.Array, shape: jax.Array) -> jax.Array:
    """Index of the anchor closest to each ground-truth end point: ``[M, 2], [B, T, 2] -> [B]``."""
    d = jp.linalg.norm(shape[:, None, -1] - anchors[None], axis=-1)
    return jp.argmin(d, -1)


def layer_gmm(out: dict, layer: int) -> dist.GMM:
    return dist.GMM(logits=out["logits"][layer], mean=out["mean"][layer],
                    log_std=out["log_std"][layer], rho=out["rho"][layer])


def agdm_loss(out: dict, batch: dict, anchors: jax.Array, variant: str = "gmm",
              cls_weight: float = 1.0):
    """Anchor-guided distribution matching, averaged over the decoder layers.

    Each sample is assigned the anchor nearest its end point (in trajectory-shape space); the
    loss is the NLL of the shape under that mode's Gaussian (none for ``discrete``), the
    cross-entropy of the mode weights on it, and the L2 error of its velocity scale.

    Args:
        out: the policy's per-layer heads, ``logits / scale [L, B, M]``, ``mean / log_std
            [L, B, M, T, 2]``, ``rho [L, B, M, T]``.
        batch: ``waypoints [B, T, 2]`` (normalised by the spacing), ``velocity_scale [B]``.
        anchors: ``[M, 2]`` K-means end points of the trajectory shapes.
        variant: ``gmm`` | ``single`` | ``discrete``.
        cls_weight: the weight of the cross-entropy in the sum.

    Returns:
        ``(loss [], metrics)``; metrics ``loss/{total,nll,cls,reg}`` (the parts unweighted).
    """
    shape = target_shape(batch["waypoints"], batch["velocity_scale"])
    h = assign_modes(anchors, shape)
    n_layers = out["logits"].shape[0]
    total, parts = 0.0, {"nll": 0.0, "cls": 0.0, "reg": 0.0}
    for layer in range(n_layers):
        gmm = layer_gmm(out, layer)
        log_q = jax.nn.log_softmax(gmm.logits)
        cls = -jp.take_along_axis(log_q, h[:, None], -1)[:, 0]
        v_h = jp.take_along_axis(out["scale"][layer], h[:, None], -1)[:, 0]
        reg = (v_h - batch["velocity_scale"]) ** 2
        if variant == "discrete":
            nll = jp.zeros_like(cls)
        else:
            nll = -dist.mode_log_prob(gmm, shape, h)
        total = total + (nll + cls_weight * cls + reg).mean()
        for k, v in (("nll", nll), ("cls", cls), ("reg", reg)):
            parts[k] = parts[k] + v.mean()
    metrics = {f"loss/{k}": v / n_layers for k, v in parts.items()}
    metrics["loss/total"] = total / n_layers
    return total / n_layers, metrics


def predicted_trajectories(out: dict, anchors: jax.Array, variant: str = "gmm",
                           layer: int = -1) -> tuple[jax.Array, jax.Array]:
    """Per-mode normalised waypoints ``[B, M, T, 2]`` (shape x scale) and scores ``[B, M]``."""
    if variant == "discrete":
        t = out["mean"].shape[-2]
        frac = (jp.arange(t) + 1.0) / t
        shape = jp.broadcast_to(anchors[None, :, None] * frac[None, None, :, None],
                                out["mean"][layer].shape)
    else:
        shape = out["mean"][layer]
    traj = shape * out["scale"][layer][..., None, None]
    return traj, jax.nn.softmax(out["logits"][layer])


def min_ade_fde(traj: jax.Array, probs: jax.Array, gt: jax.Array, k: int = 6):
    """minADE / minFDE over the ``k`` most likely modes: ``[B, M, T, 2], [B, M], [B, T, 2]``."""
    k = min(k, traj.shape[1])
    top = jp.argsort(-probs, -1)[:, :k]
    cand = jp.take_along_axis(traj, top[..., None, None], 1)
    err = jp.linalg.norm(cand - gt[:, None], axis=-1)                # [B, k, T]
    return err.mean(-1).min(-1), err[..., -1].min(-1)


def average_precision(scores: np.ndarray, matched: np.ndarray, n_gt: int) -> float:
    """All-point interpolated AP of detections sorted by score (VOC / Waymo style)."""
    order = np.argsort(-scores, kind="stable")
    tp = matched[order].astype(np.float64)
    fp = 1.0 - tp
    tp_c, fp_c = np.cumsum(tp), np.cumsum(fp)
    recall = tp_c / max(n_gt, 1)
    precision = tp_c / np.maximum(tp_c + fp_c, 1e-12)
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    idx = np.nonzero(mrec[1:] != mrec[:-1])[0]
    return float(((mrec[idx + 1] - mrec[idx]) * mpre[idx + 1]).sum())


def mode_scores(probs, anchors, waypoints, scale) -> dict[str, float]:
    """How well the scores pick the assigned mode (the anchor closest to the ground truth's
    normalised end point): ``probs [B, M]``, ``anchors [M, 2]``, ``waypoints [B, T, 2]``,
    ``scale [B]`` -> argmax accuracy, mean weight of the assigned mode, mean argmax weight."""
    h = np.asarray(assign_modes(jp.asarray(anchors), target_shape(jp.asarray(waypoints),
                                                                   jp.asarray(scale))))
    probs = np.asarray(probs)
    rows = np.arange(len(h))
    return {"mode_acc": float((probs.argmax(-1) == h).mean()),
            "p_assigned": float(probs[rows, h].mean()), "p_max": float(probs.max(-1).mean())}


def mean_average_precision(traj: np.ndarray, probs: np.ndarray, gt: np.ndarray,
                           thresholds=(0.5, 1.0, 2.0)) -> float:
    """mAP as in motion forecasting: every mode is a detection with confidence q_m; it is a
    true positive if its end point lies within the threshold of the ground-truth end point
    and it is the most confident such mode of its sample (later matches are false positives,
    as duplicates); one ground truth per sample. AP is averaged over the thresholds
    (in normalised units, i.e. multiples of the dataset's waypoint spacing)."""
    traj, probs, gt = np.asarray(traj), np.asarray(probs), np.asarray(gt)
    fde = np.linalg.norm(traj[:, :, -1] - gt[:, None, -1], axis=-1)    # [B, M]
    aps = []
    for thr in thresholds:
        hit = fde < thr
        order = np.argsort(-probs, axis=1, kind="stable")
        hit_sorted = np.take_along_axis(hit, order, 1)
        first = hit_sorted & (np.cumsum(hit_sorted, 1) == 1)
        matched = np.zeros_like(hit)
        np.put_along_axis(matched, order, first, 1)
        aps.append(average_precision(probs.reshape(-1), matched.reshape(-1), len(gt)))
    return float(np.mean(aps))
