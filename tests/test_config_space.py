"""Configuration spaces over MuJoCo model parameters, and ConfigurableMujocoEnv."""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
import torch

import bilevel_torchrl.envs  # noqa: F401  (registers the ConfigurableReacher ids)
from bilevel_torchrl.envs import (
    REACHER_RESET_NOISE,
    ConfigSpace,
    ConfigurableMujocoEnv,
    Param,
    halfcheetah_friction_space,
    hopper_physics_space,
    reacher_target_space,
)
from bilevel_torchrl.objective import change_cost

pytestmark = pytest.mark.filterwarnings("ignore:.*settotalmass.*")


def model_arrays(model):
    return {k: getattr(model, k).copy() for k in
            ("body_mass", "body_inertia", "geom_friction", "actuator_gear", "body_pos",
             "site_pos")} | {"gravity": model.opt.gravity.copy()}


def assert_same_arrays(a, b):
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.fixture(scope="module")
def hopper():
    return gym.make("Hopper-v5")


# -------------------------------------------------------- every kind writes its field
def test_each_kind_writes_its_field_and_reads_back():
    env = gym.make("Hopper-v5")
    m = env.unwrapped.model
    space = ConfigSpace([
        Param("body_mass", 1.0, 10.0, target="torso"),
        Param("geom_friction", 0.1, 3.0, target="foot_geom"),
        Param("gravity", -20.0, 0.0, index=2),
        Param("actuator_gear", 10.0, 400.0, target="leg_joint"),
        Param("body_pos", -1.0, 1.0, target="thigh", index=0),
        Param("joint_qpos", -1.0, 1.0, target="rooty"),
    ])
    assert space.dim == 6 and len(space.names) == 6
    assert space.low.dtype == torch.float64 and space.low.shape == (6,)
    torso, foot = m.body("torso").id, m.geom("foot_geom").id
    inertia0 = m.body_inertia[torso].copy()
    before = model_arrays(m)
    values = np.array([7.0, 0.5, -4.9, 123.0, 0.25, 0.3])
    wrapped = ConfigurableMujocoEnv(env, space, values)
    assert_same_arrays(before, model_arrays(m))  # effective at the next reset only
    _, info = wrapped.reset(seed=0)
    assert m.body_mass[torso] == 7.0
    np.testing.assert_allclose(m.body_inertia[torso], inertia0 * 7.0 / before["body_mass"][torso])
    assert m.body_subtreemass[torso] == pytest.approx(m.body_mass[1:].sum())  # mj_setConst
    assert m.geom_friction[foot, 0] == 0.5
    np.testing.assert_array_equal(m.geom_friction[foot, 1:], before["geom_friction"][foot, 1:])
    assert m.opt.gravity[2] == -4.9 and m.opt.gravity[0] == 0.0
    leg = m.joint("leg_joint").id
    act = [i for i in range(m.nu) if m.actuator_trnid[i, 0] == leg]
    assert m.actuator_gear[act, 0].tolist() == [123.0]
    assert m.body_pos[m.body("thigh").id, 0] == 0.25
    d = env.unwrapped.data
    assert d.qpos[m.jnt_qposadr[m.joint("rooty").id]] == 0.3
    assert d.qvel[m.jnt_dofadr[m.joint("rooty").id]] == 0.0
    np.testing.assert_array_equal(info["config"], values)
    np.testing.assert_array_equal(wrapped.config, values)
    # Back to the nominal model.
    wrapped.set_config(None)
    wrapped.reset(seed=0)
    np.testing.assert_allclose(wrapped.config[:5], wrapped.nominal[:5])


def test_site_pos_and_geom_selectors():
    env = gym.make("Reacher-v5")
    m = env.unwrapped.model
    spec = mujoco.MjSpec.from_string(
        "<mujoco><worldbody><body name='b' pos='0 0 1'><geom size='.1'/>"
        "<site name='s' pos='.1 .2 .3'/></body></worldbody></mujoco>")
    small = spec.compile()
    space = ConfigSpace([Param("site_pos", -1, 1, target="s", index=1)])
    np.testing.assert_array_equal(space.nominal(small), [0.2])
    space.apply(small, [0.7])
    assert small.site_pos[0, 1] == 0.7 and small.site_pos[0, 2] == 0.3
    every = ConfigSpace([Param("geom_friction", 0.0, 2.0, target="*")])
    every.apply(m, [0.3])
    np.testing.assert_array_equal(m.geom_friction[:, 0], 0.3)
    group = ConfigSpace([Param("geom_friction", 0.0, 2.0, target="group:0")])
    group.apply(m, [0.6])
    np.testing.assert_array_equal(m.geom_friction[:, 0], 0.6)
    with pytest.raises(ValueError, match="no geom in group 5"):
        ConfigSpace([Param("geom_friction", 0.0, 2.0, target="group:5")]).apply(m, [0.1])


def test_values_are_clipped_to_the_bounds():
    env = gym.make("Hopper-v5")
    space = hopper_physics_space()
    real = space.apply(env, [100.0, -1.0])
    np.testing.assert_array_equal(real, [7.5, 0.3])
    np.testing.assert_array_equal(space.read(env), [7.5, 0.3])


# --------------------------------------------------------------- physics checks
def _in_air(env):
    """Hopper 2 m above its rest height, at rest, armature off (so that Newton's law for
    the centre of mass holds exactly); returns (model, data)."""
    u = env.unwrapped
    env.reset(seed=0)
    m, d = u.model, u.data
    m.dof_armature[:] = 0.0
    d.qpos[:] = u.init_qpos
    d.qpos[1] += 2.0
    d.qvel[:] = 0.0
    d.ctrl[:] = 0.0
    mujoco.mj_forward(m, d)
    assert d.ncon == 0
    return m, d


def _com_acc(m, d, torso):
    jac = np.zeros((3, m.nv))
    mujoco.mj_jacSubtreeCom(m, d, jac, torso)
    return jac @ d.qacc  # qvel = 0: no velocity-product term


def test_torso_mass_free_fall_unchanged_force_response_scales():
    f = 50.0
    out = {}
    for factor in (1.0, 2.0):
        env = gym.make("Hopper-v5")
        m = env.unwrapped.model
        torso = m.body("torso").id
        space = ConfigSpace([Param("body_mass", 0.5, 20.0, target="torso")])
        space.apply(env, [m.body_mass[torso] * factor])
        m, d = _in_air(env)
        free_z = d.qacc[1]
        d.xfrc_applied[torso, 2] = f
        mujoco.mj_forward(m, d)
        out[factor] = (free_z, _com_acc(m, d, torso)[2], m.body_mass.sum())
    g = 9.81
    for free_z, _, _ in out.values():
        assert free_z == pytest.approx(-g, abs=1e-9)  # falls the same whatever the mass
    for acc, total in ((out[1.0][1], out[1.0][2]), (out[2.0][1], out[2.0][2])):
        assert acc + g == pytest.approx(f / total, rel=1e-6)  # a = F / M
    ratio = (out[2.0][1] + g) / (out[1.0][1] + g)
    assert ratio == pytest.approx(out[1.0][2] / out[2.0][2], rel=1e-6)
    assert ratio < 0.85


def test_gravity_component_sets_free_fall_acceleration():
    env = gym.make("Hopper-v5")
    space = ConfigSpace([Param("gravity", -20.0, 0.0, index=2),
                         Param("gravity", -5.0, 5.0, index=0)])
    space.apply(env, [-3.0, 1.5])
    m, d = _in_air(env)
    torso = m.body("torso").id
    np.testing.assert_allclose(_com_acc(m, d, torso), [1.5, 0.0, -3.0], atol=1e-9)
    assert d.qacc[1] == pytest.approx(-3.0, abs=1e-9)


def test_gear_scales_actuator_force():
    forces = []
    for gear in (100.0, 200.0):
        env = gym.make("Hopper-v5")
        space = ConfigSpace([Param("actuator_gear", 1.0, 400.0, target="thigh_joint")])
        space.apply(env, [gear])
        m, d = _in_air(env)
        d.ctrl[:] = 0.5
        mujoco.mj_forward(m, d)
        forces.append(d.qfrc_actuator.copy())
    np.testing.assert_allclose(forces[1][3], 2.0 * forces[0][3])
    np.testing.assert_allclose(forces[1][4:], forces[0][4:])  # the other actuators: unchanged


def test_friction_changes_sliding():
    """A block pushed along the floor slides further on lower friction."""
    xml = ("<mujoco><worldbody><geom name='floor' type='plane' size='5 5 .1'/>"
           "<body name='box' pos='0 0 .1'><freejoint/><geom type='box' size='.1 .1 .1' "
           "mass='1'/></body></worldbody></mujoco>")
    travelled = []
    for mu in (0.2, 0.8):
        m = mujoco.MjModel.from_xml_string(xml)
        d = mujoco.MjData(m)
        ConfigSpace([Param("geom_friction", 0.0, 2.0, target="*")]).apply(m, [mu])
        d.qvel[0] = 2.0
        for _ in range(1500):
            mujoco.mj_step(m, d)
        travelled.append(d.qpos[0])
    # Coulomb: v^2 / (2 mu g) while sliding.
    assert travelled[0] == pytest.approx(4.0 / (2 * 0.2 * 9.81), rel=0.05)
    assert travelled[1] == pytest.approx(4.0 / (2 * 0.8 * 9.81), rel=0.05)


# ------------------------------------------------------------- errors, unchanged env
@pytest.mark.parametrize("param, match", [
    (Param("body_mass", 1, 2, target="torsoo"), r"no body named 'torsoo'.*'torso'"),
    (Param("geom_friction", 0, 2, target="flor"), r"no geom named 'flor'.*'floor'"),
    (Param("actuator_gear", 1, 2, target="hip"), r"no actuator named 'hip'.*'thigh_joint'"),
    (Param("site_pos", 0, 1, target="tip", index=0), r"no site named 'tip'.*\[\]"),
    (Param("joint_qpos", 0, 1, target="knee"), r"no joint named 'knee'.*'rooty'"),
])
def test_bad_names_are_named_with_the_valid_ones(hopper, param, match):
    m = hopper.unwrapped.model
    before = model_arrays(m)
    space = ConfigSpace([Param("gravity", -20, 0, index=2), param])
    with pytest.raises(ValueError, match=match):
        space.apply(hopper, [-1.0, 0.5])
    with pytest.raises(ValueError, match=match):
        ConfigurableMujocoEnv(hopper, space)
    assert_same_arrays(before, model_arrays(m))


@pytest.mark.parametrize("kwargs, match", [
    ({"kind": "mass", "low": 0, "high": 1}, "Param.kind"),
    ({"kind": "body_mass", "low": 2, "high": 1, "target": "t"}, "low < high"),
    ({"kind": "body_mass", "low": 0, "high": 1, "target": "t"}, "mass must be > 0"),
    ({"kind": "gravity", "low": float("nan"), "high": 1, "index": 2}, "low: must be a finite"),
    ({"kind": "gravity", "low": 0, "high": float("inf"), "index": 2}, "high: must be a finite"),
    ({"kind": "gravity", "low": 0, "high": 1, "index": 3}, "index"),
    ({"kind": "gravity", "low": 0, "high": 1}, "index"),
    ({"kind": "body_mass", "low": 1, "high": 2}, "target"),
    ({"kind": "geom_friction", "low": -1, "high": 1, "target": "*"}, "friction must be >= 0"),
    ({"kind": "gravity", "low": 0, "high": 1, "index": 0, "noise": -1}, "noise"),
    ({"kind": "gravity", "low": 0, "high": 1, "index": 0, "limits": (0.5, 1)}, "limits"),
])
def test_bad_params(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Param(**kwargs)


def test_bad_spaces():
    with pytest.raises(ValueError, match="at least one"):
        ConfigSpace([])
    with pytest.raises(ValueError, match="duplicate names"):
        ConfigSpace([Param("gravity", 0, 1, index=0, name="g"),
                     Param("gravity", 0, 1, index=1, name="g")])
    overlap = ConfigSpace([Param("geom_friction", 0, 2, target="*"),
                           Param("geom_friction", 0, 2, target="floor")])
    with pytest.raises(ValueError, match="same MuJoCo field"):
        overlap.resolve(gym.make("Hopper-v5").unwrapped.model)


@pytest.mark.parametrize("values, match", [
    ([1.0], r"shape \(2,\).*torso_mass"),
    ([[1.0, 1.0]], r"shape \(2,\)"),
    ([3.0, float("nan")], r"values\[1\] \(friction\): must be finite, got nan"),
    ("ab", "must be 2 numbers"),
])
def test_bad_values_leave_the_env_unchanged(values, match):
    env = ConfigurableMujocoEnv(gym.make("Hopper-v5"), hopper_physics_space(), [3.0, 1.0])
    env.reset(seed=0)
    m = env.unwrapped.model
    before, config = model_arrays(m), env.pending_config
    with pytest.raises(ValueError, match=match):
        env.set_config(values)
    with pytest.raises(ValueError, match=match):
        env.space.apply(env, values)
    np.testing.assert_array_equal(env.pending_config, config)
    env.reset(seed=0)
    assert_same_arrays(before, model_arrays(m))


def test_joint_params_need_data():
    m = gym.make("Reacher-v5").unwrapped.model
    with pytest.raises(ValueError, match="MjData"):
        reacher_target_space().read(m)
    with pytest.raises(ValueError, match="gymnasium MuJoCo env"):
        hopper_physics_space().read("Hopper-v5")


# -------------------------------------------------------------------------- cost
def test_cost_with_weights_against_independent_computation():
    space = hopper_physics_space()
    g = torch.Generator().manual_seed(0)
    delta = torch.randn(5, 3, 2, generator=g, dtype=torch.float64)
    w = [0.5, 2.0]
    expected = 0.3 * torch.sqrt((0.5 * delta[..., 0]) ** 2 + (2.0 * delta[..., 1]) ** 2)
    torch.testing.assert_close(space.cost(delta, 0.3, weights=w), expected)
    torch.testing.assert_close(space.cost(delta, 0.3), change_cost(delta, 0.3))
    with pytest.raises(ValueError, match=r"delta: must have shape \[\.\.\., 2\]"):
        space.cost(delta[..., :1], 0.3)
    with pytest.raises(ValueError, match=r"weights\[0\] \(torso_mass\): must be >= 0"):
        space.cost(delta, 0.3, weights=[-1.0, 1.0])
    with pytest.raises(ValueError, match="lambda_cost"):
        space.cost(delta, float("nan"))


# ------------------------------------------------------------------------- noise
def test_realization_noise_is_seeded_and_reproducible():
    space = ConfigSpace([Param("body_mass", 1.0, 8.0, target="torso", noise=0.2),
                         Param("gravity", -12.0, -8.0, index=2, noise=0.1, limits=(-20, 0))])
    real = []
    for _ in range(2):
        env = ConfigurableMujocoEnv(gym.make("Hopper-v5"), space, seed=7)
        real.append([env.set_config([4.0, -9.81]) for _ in range(3)])
        env.reset(seed=0)
        np.testing.assert_array_equal(env.config, real[-1][-1])
    np.testing.assert_array_equal(np.array(real[0]), np.array(real[1]))
    assert not np.allclose(real[0][0], [4.0, -9.81])
    assert not np.array_equal(real[0][0], real[0][1])
    other = ConfigurableMujocoEnv(gym.make("Hopper-v5"), space, seed=8)
    assert not np.array_equal(other.set_config([4.0, -9.81]), real[0][0])
    # Noise draws do not move the env's own initial-state stream.
    a, b = (ConfigurableMujocoEnv(gym.make("Hopper-v5"), space, seed=s) for s in (1, 2))
    a.set_config([4.0, -9.81])
    b.set_config([4.0, -9.81])
    a.reset(seed=3)
    b.reset(seed=3)
    np.testing.assert_array_equal(a.unwrapped.data.qpos, b.unwrapped.data.qpos)


# --------------------------------------------------------- Reacher's target as a space
@pytest.mark.parametrize("noise", [0.0, 0.02])
def test_reacher_target_space_reproduces_configurable_reacher(noise):
    targets = [(0.1, -0.15), (0.3, 0.05), (-0.2, 0.2)]
    ref = gym.make("bilevel_torchrl/ConfigurableReacher-v0", target=targets[0],
                   config_noise=noise, seed=5)
    env = ConfigurableMujocoEnv(gym.make("Reacher-v5"), reacher_target_space(0.25, noise),
                                targets[0], reset_noise=REACHER_RESET_NOISE, seed=5)
    rng = np.random.default_rng(0)
    for k, seed in enumerate((0, 1, None)):
        if k:
            np.testing.assert_array_equal(env.set_config(targets[k]),
                                          ref.unwrapped.set_target(targets[k]))
        o_ref, i_ref = ref.reset(seed=seed)
        o, info = env.reset(seed=seed)
        np.testing.assert_array_equal(o, o_ref)
        np.testing.assert_array_equal(info["config"], i_ref["target"])
        np.testing.assert_array_equal(info["config_ideal"], i_ref["target_ideal"])
        for _ in range(50):
            a = rng.uniform(-1, 1, 2).astype(np.float32)
            o_ref, r_ref, te_ref, tr_ref, _ = ref.step(a)
            o, r, te, tr, _ = env.step(a)
            np.testing.assert_array_equal(o, o_ref)
            # Reacher-v5 takes the distance with np.linalg.norm, ConfigurableReacher with
            # math.sqrt: equal up to rounding.
            assert r == pytest.approx(r_ref, abs=1e-12)
            assert (te, tr) == (te_ref, tr_ref)
        np.testing.assert_array_equal(env.config, ref.unwrapped.target)


def test_unconfigured_reacher_space_is_reacher_v5():
    ref = gym.make("Reacher-v5")
    env = ConfigurableMujocoEnv(gym.make("Reacher-v5"), reacher_target_space(),
                                reset_noise=REACHER_RESET_NOISE)
    o_ref, _ = ref.reset(seed=4)
    o, info = env.reset(seed=4)
    np.testing.assert_array_equal(o, o_ref)
    np.testing.assert_array_equal(info["config"], o_ref[4:6])


def test_reacher_space_bounds():
    with pytest.raises(ValueError, match="bounds"):
        reacher_target_space(0.3)


# ----------------------------------------------------------------- example spaces
def test_example_spaces_resolve_and_hold_nominal():
    h = ConfigurableMujocoEnv(gym.make("Hopper-v5"), hopper_physics_space())
    assert h.space.names == ("torso_mass", "friction")
    lo, hi = h.space.low.numpy(), h.space.high.numpy()
    assert ((lo <= h.nominal) & (h.nominal <= hi)).all()
    c = ConfigurableMujocoEnv(gym.make("HalfCheetah-v5"), halfcheetah_friction_space())
    np.testing.assert_allclose(c.nominal, [0.4])
    c.set_config([1.0])
    c.reset(seed=0)
    np.testing.assert_array_equal(c.unwrapped.model.geom_friction[:, 0], 1.0)
