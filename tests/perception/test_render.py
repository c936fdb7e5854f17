"""Fisheye rendering and the synthetic dataset (offscreen OpenGL: EGL on these machines)."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.dataset import DatasetCfg, generate, yolo_line
from dexdribbler.perception.observer import MountedCamera
from dexdribbler.perception.render import FisheyeRenderer, cube_lookup, mask_box
from dexdribbler.sim.randomization import DomainRandCfg
from dexdribbler.sim.world import WorldCfg, compile_scene


def test_cube_lookup_centre_edges_and_field_of_view() -> None:
    camera = FisheyeCamera(focal_px=67.5, width_px=232, height_px=200)
    face = 64
    map_x, map_y = cube_lookup(camera, face)
    cx, cy = camera.principal_point
    # the principal point looks along the axis: the centre of the front face (face 0)
    assert map_x[int(cy), int(cx)] == pytest.approx(face / 2, abs=1.0)
    assert map_y[int(cy), int(cx)] == pytest.approx(face / 2, abs=1.0)
    theta = np.hypot(*np.meshgrid(np.arange(232) + 0.5 - cx, np.arange(200) + 0.5 - cy)) / camera.focal_px
    outside = theta > camera.max_theta_rad
    assert outside.any() and (map_x[outside] == -1).all()
    inside = ~outside
    assert (map_x[inside] >= -0.5).all() and (map_x[inside] <= 5 * face - 0.5).all()
    assert (map_y[inside] >= -0.5).all() and (map_y[inside] <= face - 0.5).all()
    # 90 deg off axis to the right lands on the right face (face 1), at its centre
    u = int(cx + camera.focal_px * np.pi / 2)
    assert face <= map_x[int(cy), u] < 2 * face


@pytest.fixture(scope="module")
def scene() -> tuple:
    robot, _, model, index = compile_scene(WorldCfg(randomization=DomainRandCfg(enabled=False)))
    return robot, model, index


def _place(model: mujoco.MjModel, index: object, ball_xyz: tuple[float, float, float]) -> mujoco.MjData:
    data = mujoco.MjData(model)
    b, c = index.base_qpos.start, index.ball_qpos.start  # type: ignore[attr-defined]
    data.qpos[b : b + 7] = [0.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0]
    data.qpos[c : c + 3] = ball_xyz
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize(
    ("camera", "ball_xyz"),
    [("front_fisheye", (0.9, 0.3, 0.09)), ("front_fisheye", (0.6, -0.9, 0.09)), ("down_fisheye", (0.45, 0.1, 0.09))],
)
def test_rendered_ball_lies_where_the_camera_model_projects_it(scene: tuple, camera: str, ball_xyz: tuple) -> None:
    robot, model, index = scene
    mount = MountedCamera.from_robot(robot, camera)
    renderer = FisheyeRenderer(model, mount, camera, face_px=128, scale=0.25)
    data = _place(model, index, ball_xyz)
    image = renderer.render(data)
    box = mask_box(renderer.object_mask(data, index.ball_geom_id))
    renderer.close()
    assert image.shape == (200, 232, 3) and image.dtype == np.uint8 and image.max() > 0
    assert box is not None
    ball_b = np.asarray(ball_xyz) - [0.0, 0.0, 0.3]
    pixel, visible = renderer.camera.project(mount.rot_bc.T @ (ball_b - mount.pos_bc))
    assert visible
    centre = (box[:2] + box[2:]) / 2
    assert np.abs(centre - pixel).max() < 3.0, (centre, pixel)


def test_ball_behind_the_front_camera_has_no_box(scene: tuple) -> None:
    robot, model, index = scene
    renderer = FisheyeRenderer(model, MountedCamera.from_robot(robot, "front_fisheye"), "front_fisheye", 64, 0.25)
    data = _place(model, index, (-1.5, 0.0, 0.09))
    assert mask_box(renderer.object_mask(data, index.ball_geom_id)) is None
    renderer.close()


def test_dataset_writes_images_and_yolo_labels(tmp_path: object) -> None:
    out = tmp_path / "data"  # type: ignore[operator]
    summary = generate(
        DatasetCfg(out=str(out), num_scenes=3, val_fraction=0.34, scale=0.25, face_px=96), progress=False
    )
    assert summary["images"] == 6
    records = json.loads((out / "boxes.json").read_text())["records"]
    assert {r["camera"] for r in records} == {"front_fisheye", "down_fisheye"}
    for record in records:
        image = out / record["image"]
        assert image.is_file()
        label = (out / record["image"].replace("images", "labels", 1)).with_suffix(".txt").read_text().split()
        if record["box_px"] is None:
            assert label == []
        else:
            values = [float(v) for v in label]
            assert values[0] == 0 and all(0.0 <= v <= 1.0 for v in values[1:])
    assert "names:\n  0: ball" in (out / "dataset.yaml").read_text()
    assert yolo_line(np.array([10.0, 20.0, 30.0, 60.0]), 100, 200) == "0 0.200000 0.200000 0.200000 0.200000"


def test_dataset_options_are_checked() -> None:
    with pytest.raises(ValueError, match="--num-scenes must be >= 1, got 0"):
        DatasetCfg(num_scenes=0)
    with pytest.raises(ValueError, match=r"--scale must be in \(0, 1\], got 2"):
        DatasetCfg(scale=2)
