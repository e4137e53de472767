"""Legged robots in physics: the Go2-class / G1-class MJCF (masses, sizes, limits, standing at
zero action), the joystick envs (jit / vmap, determinism, reward terms on hand cases,
commands, falls), the brax-PPO training job (tiny run, resume, policy file) and the walking
hierarchy in the sidewalk scenes. Tests that compile an MJX env are marked slow."""

from __future__ import annotations

import dataclasses
import json

import jax
import jax.numpy as jp
import mujoco
import numpy as np
import pytest

import envs
from envs import locomotion as loco
from envs.robots.base import assets_dir
from envs.typed_config import ConfigError


def _model(name: str) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(assets_dir() / name))


def _body_mass(m, name):
    return float(m.body_mass[m.body(name).id])


def _stand(m: mujoco.MjModel, seconds: float):
    """CPU MuJoCo from the home keyframe at the home targets -> (root z, xy) per step."""
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    zs, xys = [], []
    for _ in range(int(seconds / m.opt.timestep)):
        mujoco.mj_step(m, d)
        zs.append(d.qpos[2])
        xys.append(d.qpos[:2].copy())
    return np.array(zs), np.array(xys), d


# -- MJCF ---------------------------------------------------------------------------------
def test_go2_masses_dimensions_limits():
    m = _model("go2_scene.xml")
    assert (m.nq, m.nv, m.nu) == (19, 18, 12)
    assert m.body_subtreemass[m.body("trunk").id] == pytest.approx(15.2, abs=0.1)
    assert _body_mass(m, "trunk") == pytest.approx(6.921, abs=0.01)
    for leg in ("FL", "FR", "RL", "RR"):
        assert _body_mass(m, f"{leg}_hip") == pytest.approx(0.678, abs=1e-3)
        assert _body_mass(m, f"{leg}_thigh") == pytest.approx(1.152, abs=1e-3)
        assert _body_mass(m, f"{leg}_calf") == pytest.approx(0.241, abs=2e-3)
        # calf body 0.213 below the thigh joint, foot 0.213 below the knee, r 0.022
        assert np.allclose(m.body_pos[m.body(f"{leg}_calf").id], [0, 0, -0.213])
        foot = m.geom(f"{leg}_foot")
        assert foot.size[0] == pytest.approx(0.022)
        assert np.allclose(foot.pos, [0, 0, -0.213])
    hip = m.body_pos[m.body("FL_hip").id]
    assert np.allclose(hip[:2], [0.1934, 0.0465], atol=2e-3)
    j = {m.joint(i).name: m.jnt_range[i] for i in range(1, m.njnt)}
    assert np.allclose(j["FL_hip_joint"], [-1.0472, 1.0472], atol=1e-3)
    assert np.allclose(j["FL_calf_joint"], [-2.7227, -0.83776], atol=1e-3)
    force = {m.actuator(i).name: m.actuator_forcerange[i, 1] for i in range(m.nu)}
    assert force["FL_hip"] == force["FL_thigh"] == pytest.approx(23.7)
    assert force["FL_calf"] == pytest.approx(45.43)
    # actuators in qpos order, home pose (0, 0.9, -1.8) per leg
    assert [m.actuator_trnid[i, 0] for i in range(m.nu)] == list(range(1, 13))
    assert np.allclose(m.key("home").ctrl, [0, 0.9, -1.8] * 4)
    # only the feet touch the floor (explicit pairs); the hull is for obstacles (affinity 4)
    assert m.npair == 4 and all(m.geom_contype[g] == 0 for g in range(m.ngeom))
    assert m.geom_conaffinity[m.geom("chassis").id] == 4


def test_g1_masses_dimensions_limits():
    m = _model("g1_scene.xml")
    assert (m.nq, m.nv, m.nu) == (19, 18, 12)
    assert m.body_subtreemass[m.body("pelvis").id] == pytest.approx(33.0, abs=1.0)
    assert 0.74 <= m.key("home").qpos[2] <= 0.79
    force = {m.actuator(i).name: m.actuator_forcerange[i, 1] for i in range(m.nu)}
    for side in ("left", "right"):
        assert force[f"{side}_hip_pitch"] == pytest.approx(88)
        assert force[f"{side}_hip_roll"] == pytest.approx(139)
        assert force[f"{side}_hip_yaw"] == pytest.approx(88)
        assert force[f"{side}_knee"] == pytest.approx(139)
        assert force[f"{side}_ankle_pitch"] == force[f"{side}_ankle_roll"] == pytest.approx(50)
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    mujoco.mj_forward(m, d)
    # both soles on the floor in the home pose; the camera at a G1's head height
    for side in ("left", "right"):
        assert abs(d.site_xpos[m.site(f"{side}_foot_site").id][2]) < 5e-3
    assert 1.1 <= d.cam_xpos[m.camera("front").id][2] <= 1.35


@pytest.mark.parametrize("scene,settle,z_range", [("go2_scene.xml", 1.0, (0.22, 0.30)),
                                                  ("g1_scene.xml", 0.5, (0.72, 0.79))])
def test_standing_at_zero_action_is_stable(scene, settle, z_range):
    m = _model(scene)
    zs, xys, d = _stand(m, 5.0)
    after = int(settle / m.opt.timestep)
    assert np.isfinite(zs).all()
    assert z_range[0] <= zs[after:].min() and zs[after:].max() <= z_range[1]
    assert np.linalg.norm(xys[-1] - xys[after]) < 0.01        # no drift once settled
    assert np.abs(d.qvel).max() < 0.05


# -- joystick env -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def go2():
    cfg = envs.config_for("go2-joystick")
    cfg = dataclasses.replace(cfg, randomize=dataclasses.replace(
        cfg.randomize, push_speed=(0.0, 0.0)))
    env = loco.JoystickEnv(cfg)
    return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.mark.slow
def test_registered_and_shapes(go2):
    env, reset, step = go2
    assert {"go2-joystick", "g1-joystick"} <= set(envs.names())
    s = reset(jax.random.PRNGKey(0))
    assert {k: v.shape for k, v in s.obs.items()} == env.observation_size
    assert env.action_size == 12 and env.n_substeps == 5
    assert envs.config_for("g1-joystick").robot == "humanoid"
    assert envs.config_for("g1-joystick").gait_hz[1] > 0


@pytest.mark.slow
def test_reset_step_deterministic_and_vmapped(go2):
    env, reset, step = go2
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    vreset, vstep = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))

    def roll():
        s = vreset(keys)
        for i in range(3):
            s = vstep(s, 0.1 * jp.ones((2, 12)) * i)
        return s

    a, b = roll(), roll()
    assert np.array_equal(a.pipeline_state.qpos, b.pipeline_state.qpos)
    assert np.array_equal(a.obs["state"], b.obs["state"])
    assert not np.allclose(a.pipeline_state.qpos[0], a.pipeline_state.qpos[1])  # own worlds
    # the batched step is the unbatched step, world by world
    s1 = step(jax.tree.map(lambda x: x[0], vreset(keys)), jp.zeros(12))
    s2 = vstep(vreset(keys), jp.zeros((2, 12)))
    assert np.allclose(s1.pipeline_state.qpos, s2.pipeline_state.qpos[0], atol=1e-6)


@pytest.mark.slow
def test_stands_in_mjx_at_zero_action_without_pushes(go2):
    env, reset, step = go2
    s = reset(jax.random.PRNGKey(1))
    f = jax.jit(lambda s: jax.lax.fori_loop(0, 50, lambda _, x: step(x, jp.zeros(12)), s))
    s = f(s)                                            # 1 s
    assert float(s.done) == 0.0 and 0.2 < float(s.pipeline_state.qpos[2]) < 0.31
    up = -env._gravity(s.pipeline_state)[2]
    assert float(up) > 0.97


def _data(env, qvel=None, quat=None, q=None):
    from mujoco import mjx

    qpos = env._qpos0
    if quat is not None:
        qpos = qpos.at[3:7].set(quat)
    if q is not None:
        qpos = qpos.at[7:].set(q)
    d = mjx.make_data(env.mjx_model).replace(qpos=qpos, qvel=jp.zeros(18) if qvel is None
                                             else qvel)
    return mjx.forward(env.mjx_model, d)


@pytest.mark.slow
def test_reward_terms_hand_cases(go2):
    env, reset, _ = go2
    info = dict(reset(jax.random.PRNGKey(0)).info, command=jp.array([1.0, 0.0, 0.5]))
    d = _data(env, qvel=jp.zeros(18).at[0].set(0.5))   # upright, 0.5 m/s forward
    feet = env._feet_state(d, info)
    # tracking: exp(-|(1, 0) - (0.5, 0)|^2 / 0.25) = e^-1; yaw rate 0 vs 0.5: exp(-1)
    assert float(loco.r_tracking_lin_vel(env, d, None, info, feet, 0.0)) == pytest.approx(
        np.exp(-1.0), rel=1e-4)
    assert float(loco.r_tracking_ang_vel(env, d, None, info, feet, 0.0)) == pytest.approx(
        np.exp(-1.0), rel=1e-4)
    # the fine term (sigma 0.02): standing still at a 0.1 m/s command, exp(-0.01 / 0.02)
    slow = dict(info, command=jp.array([0.1, 0.0, 0.0]))
    d0 = _data(env)
    assert float(loco.r_tracking_lin_vel_fine(env, d0, None, slow, feet, 0.0)) == pytest.approx(
        np.exp(-0.5), rel=1e-4)
    assert float(loco.r_tracking_lin_vel(env, d0, None, slow, feet, 0.0)) == pytest.approx(
        np.exp(-0.04), rel=1e-4)
    # orientation: rolled by 0.3 rad, gravity's body-frame xy part is sin(0.3)
    th = 0.3
    dr = _data(env, quat=jp.array([np.cos(th / 2), np.sin(th / 2), 0.0, 0.0]))
    assert float(loco.r_orientation(env, dr, None, info, feet, 0.0)) == pytest.approx(
        np.sin(th) ** 2, rel=1e-4)
    # pose: home -> 1; knee 0.3 rad off (weight 0.1) -> exp(-0.1 * 0.09)
    assert float(loco.r_pose(env, d, None, info, feet, 0.0)) == pytest.approx(1.0, abs=1e-5)
    dq = _data(env, q=env._home.at[2].add(0.3))
    assert float(loco.r_pose(env, dq, None, info, feet, 0.0)) == pytest.approx(
        np.exp(-0.1 * 0.09), rel=1e-4)
    # action rate |a - a_prev|^2
    a = jp.ones(12) * 0.5
    assert float(loco.r_action_rate(env, d, a, info, feet, 0.0)) == pytest.approx(3.0)
    # joint limits: the knee 0.1 rad past 95% of its range
    knee_hi = float(env._soft_hi[2])
    dl = _data(env, q=env._home.at[2].set(knee_hi + 0.1))
    assert float(loco.r_dof_pos_limits(env, dl, None, info, feet, 0.0)) == pytest.approx(
        0.1, abs=1e-4)
    # air time: two feet touch down after 0.3 s in the air, target 0.1 -> 2 x 0.2
    touch = dict(feet, first_contact=jp.array([True, True, False, False]),
                 air_time_at_touch=jp.array([0.3, 0.3, 0.0, 0.0]))
    assert float(loco.r_feet_air_time(env, d, None, info, touch, 0.0)) == pytest.approx(0.4)
    # standing still is only penalised with a zero command
    still = dict(info, command=jp.zeros(3))
    assert float(loco.r_stand_still(env, dq, None, still, feet, 0.0)) == pytest.approx(0.3,
                                                                                      abs=1e-5)
    assert float(loco.r_stand_still(env, dq, None, info, feet, 0.0)) == 0.0
    # feet at rest on the floor: in contact, no slip
    assert bool(feet["contact"].all())


def test_commands_ranges_zero_slow_and_nav_switching():
    c = loco.CommandConfig()
    cmds = np.asarray(jax.vmap(lambda k: loco.sample_command(k, c))(
        jax.random.split(jax.random.PRNGKey(0), 4000)))
    lo, hi = np.array([c.vx[0], c.vy[0], c.wz[0]]), np.array([c.vx[1], c.vy[1], c.wz[1]])
    assert (cmds >= lo - 1e-6).all() and (cmds <= hi + 1e-6).all()
    zero = (np.abs(cmds).sum(-1) == 0).mean()
    assert zero >= c.zero_prob * 0.8                   # zeroed commands are represented
    slow = ((cmds[:, 0] >= 0.1) & (cmds[:, 0] <= 0.3) & (cmds[:, 1] == 0)).mean()
    assert slow >= c.slow_prob * 0.8
    # a navigation-like world switches its command every 0.2-1 s
    cfg = loco.LocomotionConfig()
    info = {"command": jp.zeros(3), "cmd_left": jp.asarray(0.1), "nav": jp.asarray(True)}
    step = jax.jit(lambda i, k: loco._advance_command(i, k, cfg))
    changes, key = [], jax.random.PRNGKey(1)
    for t in range(500):
        key, k = jax.random.split(key)
        prev = info["cmd_left"]
        info = step(info, k)
        if float(info["cmd_left"]) > float(prev):
            changes.append(t)
    gaps = np.diff(changes) * cfg.ctrl_dt
    assert len(gaps) > 10 and gaps.min() >= 0.2 - 1e-6 and gaps.max() <= 1.0 + cfg.ctrl_dt


@pytest.mark.slow
def test_fall_terminates_and_resets_episode_info(go2):
    env, reset, step = go2
    s = reset(jax.random.PRNGKey(0))
    flipped = s.pipeline_state.qpos.at[3:7].set(jp.array([0.0, 1.0, 0.0, 0.0]))
    s = s.replace(pipeline_state=s.pipeline_state.replace(qpos=flipped),
                  info=dict(s.info, last_act=jp.ones(12)))
    s2 = step(s, jp.ones(12))
    assert float(s2.done) == 1.0 and float(s2.metrics["fall"]) == 1.0
    assert np.array_equal(s2.info["last_act"], np.zeros(12))     # fresh episode info
    assert int(s2.info["step"]) == 0


@pytest.mark.slow
def test_domain_randomisation_per_world(go2):
    env, reset, _ = go2
    a, b = reset(jax.random.PRNGKey(0)), reset(jax.random.PRNGKey(1))
    r = env.cfg.randomize
    for s in (a, b):
        assert r.friction[0] <= float(s.info["friction"]) <= r.friction[1]
        model = env._model(s.info)
        assert np.allclose(model.pair_friction[:, 0], float(s.info["friction"]))
    assert float(a.info["friction"]) != float(b.info["friction"])
    assert not np.allclose(a.info["body_mass"], b.info["body_mass"])


# -- training job -------------------------------------------------------------------------
def test_config_errors():
    from s2e_jax import cli
    from s2e_jax import locomotion as job

    tiny = job.presets()["tiny"]
    with pytest.raises(ConfigError, match="env.robot"):
        job._check(dataclasses.replace(tiny, robot="humanoid"))
    with pytest.raises(ConfigError, match="multiple of ppo.num_envs"):
        job._check(dataclasses.replace(tiny, ppo=dataclasses.replace(tiny.ppo, num_envs=7)))
    # `robot=humanoid` alone starts from the humanoid preset (its env defaults)
    cmd = next(c for c in cli.COMMANDS if c.name == "locomotion train")
    cfg = cli.resolve_config(cmd, None, None, ["robot=humanoid"])
    assert cfg.env.robot == "humanoid" and cfg.env.gait_hz[1] > 0
    with pytest.raises(ConfigError, match="unknown config key"):
        cli.resolve_config(cmd, None, None, ["ppo.num_env=4"])


@pytest.mark.slow
def test_train_wall_clock_sums_resumed_stages():
    from s2e_jax.locomotion import train_wall_s

    rows = [{"step": 1, "wall_s": 10.0}, {"step": 2, "wall_s": 30.0}, {"step": 2, "x": 1},
            {"step": 3, "wall_s": 5.0}, {"step": 4, "wall_s": 12.5}]   # resumed at step 3
    assert train_wall_s(rows) == 42.5
    assert train_wall_s([{"step": 1, "wall_s": 7.0}]) == 7.0 and train_wall_s([]) == 0.0
    # rows naming their stage: a resumed stage whose compile outlasts the first stage's
    # last row still counts (a slow machine once hid it from the drop rule)
    staged = [{"wall_s": 31.5, "stage": 1.0}, {"wall_s": 32.0, "stage": 1.0},
              {"wall_s": 34.7, "stage": 2.0}, {"wall_s": 35.2, "stage": 2.0}]
    assert train_wall_s(staged) == pytest.approx(67.2)


@pytest.mark.slow
def test_staggered_start_spreads_the_first_episode_clocks(go2):
    """brax's training wrappers reset every world's clock to 0, so all first episodes would
    end together; ``StaggeredStart`` draws each in [0, episode_length), the same for a seed,
    and the clock then counts on (brax's auto-reset starts later episodes at 0)."""
    env = go2[0]
    rngs = jax.random.split(jax.random.PRNGKey(3), 16)
    plain = loco.wrap_for_training(False)(env, episode_length=50)
    staggered = loco.wrap_for_training(True)(env, episode_length=50)
    assert np.all(np.asarray(jax.jit(plain.reset)(rngs).info["steps"]) == 0)
    s = jax.jit(staggered.reset)(rngs)
    start = np.asarray(s.info["steps"])
    assert start.min() >= 0 and start.max() < 50 and len(set(start.tolist())) >= 8
    np.testing.assert_array_equal(start, np.asarray(jax.jit(staggered.reset)(rngs).info["steps"]))
    s1 = jax.jit(staggered.step)(s, jp.zeros((16, env.action_size)))
    np.testing.assert_array_equal(np.asarray(s1.info["steps"]), start + 1)


@pytest.mark.slow   # job-level (a training run, its resume, the policy file): `make test` runs it
def test_tiny_training_run_resume_and_policy_file(tmp_path):
    from s2e_jax import locomotion as job
    from s2e_jax.run import read_metrics

    tiny = dataclasses.replace(job.presets()["tiny"], out_dir=str(tmp_path))
    half = dataclasses.replace(tiny, ppo=dataclasses.replace(tiny.ppo, num_timesteps=128,
                                                             num_evals=1))
    job.run(half)
    (run_dir,) = tmp_path.iterdir()
    assert [s for s, _ in job._checkpoints(run_dir)] == [128]
    assert (run_dir / "policy.msgpack").is_file()
    # resume the same folder to a longer run: it continues from step 128
    job.run(dataclasses.replace(tiny, resume=str(run_dir)))
    assert [s for s, _ in job._checkpoints(run_dir)][-1] == tiny.ppo.num_timesteps
    steps = [r["step"] for r in read_metrics(run_dir)]
    assert max(steps) == tiny.ppo.num_timesteps and min(steps) >= 0
    pol = job.load_policy(run_dir / "policy.msgpack")
    card = json.loads((run_dir / "policy.json").read_text())["card"]
    assert card["env_steps"] == tiny.ppo.num_timesteps and 0 <= card["fall_rate"] <= 1
    rows = [r for r in read_metrics(run_dir) if "wall_s" in r]
    assert sorted({r["stage"] for r in rows}) == [1.0, 2.0]
    assert card["train_wall_s"] > max(r["wall_s"] for r in rows)   # both stages counted
    env = loco.JoystickEnv(pol.env_cfg)
    s = env.reset(jax.random.PRNGKey(0))
    a = jax.jit(pol.act)(s.obs)
    assert a.shape == (12,) and np.isfinite(np.asarray(a)).all()
    # a checkpoint of other networks is refused naming the file
    template = loco.init_params((64, 64), (32, 32), env.observation_size, 12,
                                jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match="128.msgpack|not a locomotion checkpoint"):
        job.load_params(job._checkpoints(run_dir)[0][1], template)


# -- the hierarchy: sidewalk navigation on simulated legs ---------------------------------
@pytest.fixture(scope="module")
def untrained_go2_policy(tmp_path_factory):
    """A walking-policy file of the tiny networks with untrained weights (it falls)."""
    from s2e_jax import locomotion as job

    cfg = job.presets()["tiny"]
    path = tmp_path_factory.mktemp("loco") / "untrained_go2.msgpack"
    job.write_policy(path, cfg, job._template(cfg.ppo, loco.JoystickEnv(cfg.env), 0),
                     {"note": "untrained"})
    return path


@pytest.mark.slow
def test_hierarchy_steps_deterministic_and_a_fall_terminates(untrained_go2_policy):
    from envs.config import CameraConfig, EnvConfig
    from envs.sidewalk import SidewalkEnv
    from tests.test_envs import TINY_SCENE

    cfg = EnvConfig(robot="quadruped", locomotion="legged",
                    locomotion_policy=str(untrained_go2_policy), task="empty",
                    scene=TINY_SCENE, camera=CameraConfig(height=16, width=16, history=2))
    env = SidewalkEnv(cfg)
    # 0.2 s navigation step = 10 policy steps x 5 substeps of 4 ms; feet pairs on the floor
    assert (env.n_sub, env.n_hold, env.sub_dt) == (50, 5, 0.004)
    assert env.mj_model.npair == 4
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    s0 = reset(jax.random.PRNGKey(0))
    assert float(s0.data.qpos[2]) == pytest.approx(0.287, abs=1e-3)
    act = jp.tile(jp.array([0.25, 0.0]), (cfg.horizon, 1)) * jp.arange(1, 11)[:, None]
    a, b = step(s0, act), step(reset(jax.random.PRNGKey(0)), act)
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert float(a.metrics["cmd/v"]) > 0 and a.info["robot"]["last_act"].shape == (12,)
    assert not np.allclose(a.info["robot"]["last_act"], 0.0)   # the policy acted
    # the camera rides on the trunk: its height moves with the body
    assert abs(float(a.data.cam_xpos[env.camera_id][2] - s0.data.cam_xpos[env.camera_id][2])) > 1e-4
    # upside down: a fall, the episode ends (terminal reason 4), in eval mode too
    flipped = s0.data.qpos.at[3:7].set(jp.array([0.0, 1.0, 0.0, 0.0]))
    f = step(s0.replace(data=s0.data.replace(qpos=flipped)), act)
    assert float(f.done) == 1.0 and int(f.info["terminal_reason"]) == 4


@pytest.mark.slow
def test_walking_policy_of_another_robot_is_refused(untrained_go2_policy):
    from envs.robots import make_robot

    with pytest.raises(ValueError, match="trained for quadruped"):
        make_robot("humanoid", "legged", str(untrained_go2_policy))


@pytest.mark.slow
def test_locomotion_eval_cli_reports_tracking(untrained_go2_policy, tmp_path, capsys):
    from s2e_jax import cli

    out = tmp_path / "report.json"
    assert cli.main(["locomotion", "eval", "--preset", "tiny", str(untrained_go2_policy),
                     f"out={out}"]) == 0
    rep = json.loads(out.read_text())
    assert set(rep) >= {"tracking_error_v", "tracking_error_w", "slow_speed_ratio_min",
                        "fall_rate", "per_command"}
    assert len(rep["per_command"]) == 9      # stand, 2 forward, side, turn, arc, 3 slow
    assert "v error" in capsys.readouterr().out
    # a missing policy file: one line, exit 2, naming the file
    assert cli.main(["locomotion", "eval", str(tmp_path / "nope.msgpack")]) == 2
    assert "nope.msgpack" in capsys.readouterr().err


# -- the shipped walking policies ---------------------------------------------------------
@pytest.mark.parametrize("robot", ["quadruped", "humanoid"])
def test_default_config_is_the_one_the_shipped_policy_trained_with(robot):
    """`s2e locomotion train robot=R` with no overrides reproduces the env (rewards, commands,
    randomisation) of assets/locomotion/<R>.json: the fine tracking term on for the Go2,
    off for the G1."""
    import json

    from envs.typed_config import to_dict
    from s2e_jax import locomotion as job

    card = json.loads(loco.shipped_policy(robot).with_suffix(".json").read_text())
    preset = json.loads(json.dumps(to_dict(job.presets()[robot].env)))
    assert preset == card["env"]
    assert card["env"]["reward"]["tracking_lin_vel_fine"] == (1.0 if robot == "quadruped"
                                                              else 0.0)


@pytest.mark.slow
@pytest.mark.parametrize("robot,speed,min_steps,finished", [
    ("quadruped", 0.75, 100_000_000, True),     # go2.msgpack: one H100, 101.6M env steps
    ("humanoid", 0.5, 150_000_000, True),       # g1.msgpack: one H100 + one H200, 150.7M
])
def test_shipped_policy_walks_and_turns_on_the_cpu(robot, speed, min_steps, finished):
    """assets/locomotion/<robot>.msgpack (trained on a GPU; the card says how far): 3 s at
    ``speed`` m/s forward and at ``speed`` rad/s in place, 4 worlds, no pushes: within 20%
    of the command, sideways drift under 20% of it, no fall."""
    from s2e_jax import locomotion as job

    pol = loco.load_policy(loco.shipped_policy(robot))
    assert pol.env_cfg.robot == robot and pol.card["env_steps"] >= min_steps
    assert pol.card["finished"] or not finished
    cmds = np.array([[speed, 0.0, 0.0], [0.0, 0.0, speed]], np.float32)
    res = job.track(pol.act, pol.env_cfg, cmds, worlds=4, seconds=3.0, pushes=False, seed=3)
    assert res["fell"].max() == 0.0
    lo, hi, side = 0.8 * speed - 1e-6, 1.2 * speed + 1e-6, 0.2 * speed
    assert lo <= res["v"][0, 0] <= hi and abs(res["v"][0, 1]) < side, res["v"][0]
    assert lo <= res["w"][1] <= hi and np.linalg.norm(res["v"][1]) < side, res["w"][1]


@pytest.mark.slow
@pytest.mark.parametrize("robot,z_min", [("quadruped", 0.2), ("humanoid", 0.5)])
def test_sidewalk_legged_robot_walks_forward_on_its_legs(robot, z_min):
    """The hierarchy with the shipped policy (the default of ``locomotion=legged``): ten
    5 Hz steps of straight-ahead waypoints at 0.5 m/s move the trunk (pelvis) about 1 m
    forward, upright, without a fall."""
    from envs.config import CameraConfig, EnvConfig
    from envs.sidewalk import SidewalkEnv
    from tests.test_envs import TINY_SCENE

    cfg = EnvConfig(robot=robot, locomotion="legged", task="empty", mode="eval",
                    scene=TINY_SCENE, camera=CameraConfig(height=16, width=16, history=2))
    env = SidewalkEnv(cfg)
    act = jp.stack([0.1 * jp.arange(1, cfg.horizon + 1), jp.zeros(cfg.horizon)], -1)

    def walk(s, _):
        s = env.step(s, act)
        return s, (s.done, s.data.qpos[2])

    s0 = env.reset(jax.random.PRNGKey(4))
    s, (done, z) = jax.jit(lambda s: jax.lax.scan(walk, s, None, length=10))(s0)
    xy0, yaw0 = env.robot.pose(s0.data.qpos)
    xy, _ = env.robot.pose(s.data.qpos)
    ahead = float(jp.dot(xy - xy0, jp.array([jp.cos(yaw0), jp.sin(yaw0)])))
    assert float(done.max()) == 0.0 and float(z.min()) > z_min
    assert 0.6 < ahead < 1.3, ahead
