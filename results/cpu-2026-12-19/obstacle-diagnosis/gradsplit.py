"""Per-term gradient norms of the AGDM loss by parameter group, at the trained BC and at init."""
import sys, jax, jax.numpy as jp, numpy as np, optax
from s2e_jax import losses
from s2e_jax.restore import load_any
from s2e_jax.models.policy import S2EPolicy, sample_goal_mode
from s2e_jax.data.loader import LoaderConfig, make_loader
import dataclasses
params, anchors, model, header = load_any(sys.argv[1])
if len(sys.argv) > 3: model = dataclasses.replace(model, min_log_std=float(sys.argv[3]))
anchors = jp.asarray(anchors)
loader = make_loader(LoaderConfig(sources=(sys.argv[2],), batch_size=128, context=model.context, horizon=model.horizon, goal_min=5, goal_max=40, threads=2))
batch = {k: jp.asarray(v) for k, v in next(loader).items()}
net = S2EPolicy(model)
gm = sample_goal_mode(jax.random.PRNGKey(0), 128, model.goal_mask_probs)
def term(p, name):
    out = net.apply({"params": p}, batch, anchors, gm, train=True)
    return losses.agdm_loss(out, batch, anchors, model.variant)[1][f"loss/{name}"]
def groups(g):
    out = {}
    for k, v in g.items():
        grp = 'visual' if k == 'visual_encoder' else 'encoder' if k.startswith(('encoder','frame_proj','patch_proj','goal','pos','mask')) else 'decoder' if k.startswith(('decoder','anchor')) else 'heads'
        out.setdefault(grp, []).append(v)
    return {k: float(optax.tree_utils.tree_norm(v)) for k, v in out.items()}
from s2e_jax.pretrain import dummy_obs
init = net.init(jax.random.PRNGKey(1), dummy_obs(model), anchors, jp.array([3]))["params"]
for label, p in (("trained", params), ("init", init)):
    for name in ("nll", "cls", "reg"):
        val, g = jax.value_and_grad(term)(p, name)
        print(label, name, round(float(val), 3), {k: round(v, 3) for k, v in sorted(groups(g).items())})
