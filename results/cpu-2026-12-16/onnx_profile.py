import json, pathlib, collections, time, numpy as np, sys
from experiments.deploy_latency import make_policy_file
from s2e_jax.artifact import export_run
from s2e_jax.export import ExportConfig
import onnxruntime as ort
d = pathlib.Path("/tmp/prof"); d.mkdir(exist_ok=True)
src = d / "policy.msgpack"
if not src.exists(): make_policy_file("small", src)
outs = sorted(d.glob("*.onnx"))
out = outs[0] if outs else export_run(ExportConfig(run=str(src), format="onnx", precision="fp32"))
print("artefact", out)
blob = pathlib.Path(out).read_bytes()
s, k = 64, 4
rng = np.random.default_rng(0)
def feed(sess):
    names = [i.name for i in sess.get_inputs()]
    shapes = {i.name: i.shape for i in sess.get_inputs()}
    print(shapes)
    return {"frames": rng.integers(0, 256, (1,) + tuple(shapes["frames"][1:]), dtype=np.uint8),
            "goal_point": np.array([[3.0, 0.5]], np.float32),
            "goal_image": rng.integers(0, 256, (1,) + tuple(shapes["goal_image"][1:]), dtype=np.uint8),
            "goal_mode": np.array([3], np.int32)}
for level in ("default", "all"):
    o = ort.SessionOptions()
    if level == "all": o.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    o.intra_op_num_threads = 2
    o.enable_profiling = True; o.profile_file_prefix = str(d / f"prof_{level}")
    sess = ort.InferenceSession(blob, o, providers=["CPUExecutionProvider"])
    f = feed(sess)
    for _ in range(5): sess.run(None, f)
    t = time.perf_counter()
    for _ in range(20): sess.run(None, f)
    print(level, "ms/call", (time.perf_counter() - t) / 20 * 1e3)
    prof = sess.end_profiling()
    ev = json.load(open(prof))
    tot = collections.Counter(); cnt = collections.Counter()
    for e in ev:
        if e.get("cat") == "Node" and e["name"].endswith("_kernel_time"):
            op = e["args"].get("op_name", "?"); tot[op] += e["dur"]; cnt[op] += 1
    allt = sum(tot.values())
    for op, v in tot.most_common(12): print(f"  {op:24s} {v/25/1e3:8.2f} ms/call  {100*v/allt:5.1f}%  n={cnt[op]//25}")
