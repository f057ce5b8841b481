"""The MJCF files: versioned names, the physical numbers of plants.md, no meshes, no downloads."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dqpid.errors import PlantError
from dqpid.plants.mjcf import MODELS_DIR, load_model, model_path

SENSORS = [mujoco.mjtSensor.mjSENS_VELOCIMETER, mujoco.mjtSensor.mjSENS_GYRO]


def test_models_are_versioned_package_files_without_meshes() -> None:
    names = sorted(p.name for p in MODELS_DIR.glob("*.xml"))
    assert names == ["husky_v1.xml", "quadrotor_v1.xml"]
    for name in names:
        text = (MODELS_DIR / name).read_text()
        assert "<mesh" not in text and "file=" not in text
    assert model_path("husky", 1) == MODELS_DIR / "husky_v1.xml"


def test_unknown_version_names_the_missing_file() -> None:
    with pytest.raises(PlantError, match=r"husky_v9\.xml.*husky_v1\.xml"):
        load_model("husky", 9)


def test_husky_numbers() -> None:
    m = load_model("husky", 1)
    assert m.opt.timestep == 0.002
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    chassis = m.body("chassis")
    assert chassis.mass[0] == pytest.approx(46.034)
    assert chassis.ipos[1] == 0.0  # CoM at y = 0 on purpose
    # fullinertia is diagonalised by MuJoCo: the trace is invariant
    assert chassis.inertia.sum() == pytest.approx(0.6022 + 1.7386 + 2.0296)
    wheels = ["front_left_wheel", "front_right_wheel", "rear_left_wheel", "rear_right_wheel"]
    pos = np.array([m.body(w).pos for w in wheels])
    assert pos[0, 1] - pos[1, 1] == pytest.approx(0.5708)  # track
    assert pos[0, 0] - pos[2, 0] == pytest.approx(0.512)  # wheelbase
    for w in wheels:
        assert m.body(w).mass[0] == pytest.approx(2.637)
        g = m.geom(w)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_SPHERE and g.size[0] == pytest.approx(0.1651)
        assert g.condim[0] == 3 and g.friction[0] == 1.0
        assert g.solref.tolist() == [0.02, 1.0]
        assert g.solimp[:3].tolist() == [0.5, 0.95, 0.01]
    assert m.nu == 4
    assert np.all(m.actuator_gainprm[:, 0] == 200.0)  # kv
    assert np.all(m.actuator_forcerange == [-60.0, 60.0])
    assert [m.sensor(i).type[0] for i in range(m.nsensor)] == SENSORS
    assert m.site("imu").bodyid[0] == chassis.id


def test_quadrotor_numbers() -> None:
    m = load_model("quadrotor", 1)
    base = m.body("base")
    assert base.mass[0] == pytest.approx(1.477)
    assert base.inertia.tolist() == pytest.approx([0.01152, 0.01152, 0.0218])
    sites = np.array([m.site(f"thrust{k}").pos for k in range(1, 5)])
    assert np.allclose(sites, [[0.275, 0, 0], [0, 0.275, 0], [-0.275, 0, 0], [0, -0.275, 0]])
    assert np.allclose(m.actuator_gear[:, 2], 1.0)
    assert m.actuator_gear[:, 5].tolist() == [0.01, -0.01, 0.01, -0.01]
    assert np.all(m.actuator_ctrlrange == [0.0, 7.5])
    assert [m.sensor(i).type[0] for i in range(m.nsensor)] == SENSORS
