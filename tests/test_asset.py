"""The USD asset carries every number of the paper's Table I, and bad assets fail loudly."""

import numpy as np
import pytest
from pxr import Usd, UsdPhysics

import warphop
from warphop import AssetError, load_asset

SHIPPED = warphop.default_asset_path()


def test_shipped_asset_has_table_I_values(asset):
    assert asset.body_mass == pytest.approx(0.173)
    assert asset.leg_mass == pytest.approx(0.010)
    assert asset.total_mass == pytest.approx(0.183)
    assert asset.body_inertia == pytest.approx((1.23e-3, 1.29e-3, 2.31e-3))
    assert asset.leg_inertia == pytest.approx((1e-5, 1e-5, 1e-5))
    assert (asset.joint_lower, asset.joint_upper) == pytest.approx((0.0, 0.08))
    assert asset.spring_stiffness == pytest.approx(604) and asset.spring_damping == pytest.approx(2)
    assert asset.joint_max_force == pytest.approx(200) and asset.joint_max_velocity == pytest.approx(12)
    assert asset.foot_offset == pytest.approx(0.295)
    assert asset.friction_static == pytest.approx(1.5) and asset.friction_dynamic == pytest.approx(1.5)
    assert asset.restitution == 0
    assert asset.gravity == pytest.approx((0, 0, -9.81))
    assert asset.motor_time_constant == pytest.approx(0.125)
    assert asset.motor_time_constant_range == pytest.approx((0.10, 0.14))
    assert asset.motor_delay_steps == 3 and asset.motor_delay_range == (2, 4)
    assert asset.control_dt == pytest.approx(0.01)
    L = 0.0813
    expected = [(-L, L), (-L, -L), (L, -L), (L, L)]
    for r, (x, y) in zip(asset.rotors, expected):
        assert r.position[:2] == pytest.approx((x, y))
        assert r.thrust_coeffs == pytest.approx((-0.237, 0.813, 0.0113))
        assert r.yaw_coeff == pytest.approx(5.4e-2)
    assert [r.spin for r in asset.rotors] == [1, -1, 1, -1]
    # the paper's quadrotor diagonal, 0.230 m: hub-to-hub distance across the frame, from the asset
    hubs = np.array([r.position[:2] for r in asset.rotors])
    assert np.linalg.norm(hubs[0] - hubs[2]) == pytest.approx(0.230, abs=1e-3)
    assert np.linalg.norm(hubs[1] - hubs[3]) == pytest.approx(0.230, abs=1e-3)


def _edited(tmp_path, edit):
    """Copy the shipped asset, apply ``edit(stage)``, save, return the path."""
    stage = Usd.Stage.Open(SHIPPED)
    edit(stage)
    out = tmp_path / "edited.usda"
    stage.GetRootLayer().Export(str(out))
    return str(out)


def _expect(path, *fragments):
    with pytest.raises(AssetError) as ei:
        load_asset(path)
    msg = str(ei.value)
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    return msg


def test_missing_leg_joint(tmp_path):
    p = _edited(tmp_path, lambda s: s.RemovePrim("/Hopper/LegJoint"))
    _expect(p, "missing leg joint", "PrismaticJoint")


def test_missing_mass(tmp_path):
    p = _edited(tmp_path, lambda s: s.GetPrimAtPath("/Hopper/Body").RemoveProperty("physics:mass"))
    _expect(p, "/Hopper/Body", "physics:mass", "missing")


def test_negative_inertia(tmp_path):
    p = _edited(
        tmp_path, lambda s: s.GetPrimAtPath("/Hopper/Leg").GetAttribute("physics:diagonalInertia").Set((1e-5, -1e-5, 1e-5))
    )
    _expect(p, "/Hopper/Leg", "physics:diagonalInertia", "positive")


def test_inverted_joint_range(tmp_path):
    def edit(s):
        j = s.GetPrimAtPath("/Hopper/LegJoint")
        j.GetAttribute("physics:upperLimit").Set(-0.05)

    _expect(_edited(tmp_path, edit), "/Hopper/LegJoint", "physics:upperLimit", "inverted")


@pytest.mark.parametrize("attr", ["warphop:thrustCoeffs", "warphop:yawCoeff", "warphop:spin", "warphop:motorIndex"])
def test_missing_rotor_attribute(tmp_path, attr):
    p = _edited(tmp_path, lambda s: s.GetPrimAtPath("/Hopper/Body/M3").RemoveProperty(attr))
    _expect(p, "/Hopper/Body/M3", attr)


def test_missing_motor_attribute(tmp_path):
    p = _edited(tmp_path, lambda s: s.GetPrimAtPath("/Hopper").RemoveProperty("warphop:motorTimeConstant"))
    _expect(p, "/Hopper", "warphop:motorTimeConstant", "missing")


def test_missing_body(tmp_path):
    p = _edited(tmp_path, lambda s: s.GetPrimAtPath("/Hopper/Leg").RemoveAPI(UsdPhysics.RigidBodyAPI))
    _expect(p, "/Hopper/Leg", "PhysicsRigidBodyAPI")


def test_non_positive_mass(tmp_path):
    p = _edited(tmp_path, lambda s: s.GetPrimAtPath("/Hopper/Body").GetAttribute("physics:mass").Set(0.0))
    _expect(p, "/Hopper/Body", "physics:mass", "positive")


def test_not_usd(tmp_path):
    p = tmp_path / "robot.usda"
    p.write_text("this is not a USD file\n")
    _expect(str(p), str(p), "not a readable USD file")
    _expect(str(tmp_path / "absent.usda"), "file not found")


def test_changing_the_usd_changes_the_simulation(tmp_path):
    """k_s read from the USD drives the dynamics: a stiffer spring compresses less."""
    from conftest import make_sim, rollout

    stiff = _edited(
        tmp_path, lambda s: s.GetPrimAtPath("/Hopper/LegJoint").GetAttribute("drive:linear:physics:stiffness").Set(1208.0)
    )
    q_nom = rollout(make_sim(), 60, rotors_on=False, pos=(0, 0, 1.2))["leg_q"].max()
    q_stiff = rollout(make_sim(asset=stiff), 60, rotors_on=False, pos=(0, 0, 1.2))["leg_q"].max()
    # undamped energy balance 1/2 k q^2 - m g q = 1/2 m v^2 gives a ratio of 1.43 for doubled k;
    # damping (zeta ~ 0.1) acts longer on the softer spring and lowers it a little
    assert 1.25 < q_nom / q_stiff < 1.45


def test_cli_bad_asset_exits_nonzero(tmp_path):
    import subprocess
    import sys

    p = tmp_path / "bad.usda"
    p.write_text('#usda 1.0\ndef Xform "Hopper" {\n')
    r = subprocess.run(
        [sys.executable, "-m", "warphop.cli", "simulate", "--asset", str(p), "--duration", "0.1"], capture_output=True, text=True
    )
    assert r.returncode == 2
    assert str(p) in r.stderr and "USD" in r.stderr
