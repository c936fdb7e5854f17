"""Rendering what the Go1's 210 deg fisheye cameras see (paper Sec. "Deployment Phase").

MuJoCo renders pinhole images only, so each fisheye frame is made from five 90 deg pinhole
renders from the camera's position (front, right, left, down, up: a cube map without its
back face, which a 210 deg lens never sees), remapped to the equidistant image r = f theta
(``perception/camera.py``) with one precomputed lookup table per camera model:

    fisheye pixel -> ray d = unproject(u, v) (camera frame) -> the cube face whose axis is
    closest to d -> pinhole pixel (S/2) (1 + d_x / d_z, 1 + d_y / d_z) in that face.

Rays beyond half the field of view are black, as on the real lens. The robot's own legs and
body are in the scene, so they occlude the ball as they do on the robot. A segmentation
render of the same faces gives the ball's visible pixels, hence exact (occlusion-aware)
boxes. The renderer uses MuJoCo's offscreen OpenGL (EGL on headless machines).
"""

from __future__ import annotations

import numpy as np

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.observer import MountedCamera


def _face(z_axis: tuple[float, float, float], y_axis: tuple[float, float, float]) -> np.ndarray:
    """Columns: the face's OpenCV axes (x right, y down, z forward) in the camera frame."""
    z, y = np.asarray(z_axis, dtype=float), np.asarray(y_axis, dtype=float)
    return np.stack([np.cross(y, z), y, z], axis=1)


FACES: tuple[np.ndarray, ...] = (
    _face((0, 0, 1), (0, 1, 0)),  # front
    _face((1, 0, 0), (0, 1, 0)),  # right
    _face((-1, 0, 0), (0, 1, 0)),  # left
    _face((0, 1, 0), (0, 0, -1)),  # down (image bottom)
    _face((0, -1, 0), (0, 0, 1)),  # up (image top)
)


def cube_lookup(camera: FisheyeCamera, face_px: int) -> tuple[np.ndarray, np.ndarray]:
    """Maps (height, width) into an atlas of the faces side by side (face_px x 5 face_px);
    -1 where the fisheye sees nothing (outside its field of view)."""
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(float)
    rays = camera.unproject(np.stack([u + 0.5, v + 0.5], axis=-1))
    theta = np.arccos(np.clip(rays[..., 2], -1.0, 1.0))
    local = np.stack([rays @ face for face in FACES])  # (5, H, W, 3): ray in each face's frame
    best = np.argmax(local[..., 2], axis=0)
    d = np.take_along_axis(local, best[None, ..., None], axis=0)[0]
    half = face_px / 2
    map_x = half * (1 + d[..., 0] / d[..., 2]) - 0.5 + best * face_px
    map_y = half * (1 + d[..., 1] / d[..., 2]) - 0.5
    outside = theta > camera.max_theta_rad
    map_x[outside], map_y[outside] = -1.0, -1.0
    return map_x.astype(np.float32), map_y.astype(np.float32)


class FisheyeRenderer:
    """Renders fisheye RGB images and ball masks of one MuJoCo camera of the scene.

    Args:
        model: the scene (the world's compiled model).
        mount: the camera's fisheye intrinsics and pose (``MountedCamera.from_robot``).
        camera_name: the MuJoCo camera on the robot (its pose is borrowed for the faces).
        face_px: resolution of each pinhole face (about 2 f for full detail).
        scale: output image size as a fraction of the camera's (e.g. 0.25 for a detector).
    """

    def __init__(
        self, model: object, mount: MountedCamera, camera_name: str, face_px: int = 320, scale: float = 1.0
    ) -> None:
        import cv2
        import mujoco

        if not 0 < scale <= 1:
            raise ValueError(f"scale must be in (0, 1], got {scale}")
        self._mj, self._cv2 = mujoco, cv2
        self.model = model
        self.camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if self.camera_id < 0:
            raise ValueError(f"the scene has no camera {camera_name!r}")
        cam = mount.camera
        self.camera = FisheyeCamera(
            focal_px=cam.focal_px * scale,
            width_px=round(cam.width_px * scale),
            height_px=round(cam.height_px * scale),
            fov_deg=cam.fov_deg,
        )
        self.face_px = face_px
        self.map_x, self.map_y = cube_lookup(self.camera, face_px)
        self.rot_bc = mount.rot_bc
        try:
            self.renderer = mujoco.Renderer(model, face_px, face_px)
        except mujoco.FatalError as exc:
            raise RuntimeError(
                "offscreen rendering needs an OpenGL context: on a machine without a display set MUJOCO_GL=egl "
                f"before MuJoCo is imported (importing dexdribbler first does it); MuJoCo said: {exc}"
            ) from exc
        # MuJoCo camera frame (x right, y up, looking along -z) of each face, in the body frame
        self._face_quats = []
        for face in FACES:
            rot_cv = self.rot_bc @ face
            rot_mj = rot_cv @ np.diag([1.0, -1.0, -1.0])
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, rot_mj.reshape(-1))
            self._face_quats.append(quat)

    def _faces(self, data: object, segmentation: bool) -> np.ndarray:
        mj, model, cid = self._mj, self.model, self.camera_id
        saved_quat, saved_fovy = model.cam_quat[cid].copy(), float(model.cam_fovy[cid])
        saved_headlight = model.vis.headlight.diffuse.copy()
        model.vis.headlight.diffuse[:] = 0.0  # a light turning with each face would draw seams; ambient stays
        atlas = []
        if segmentation:
            self.renderer.enable_segmentation_rendering()
        try:
            model.cam_fovy[cid] = 90.0
            for quat in self._face_quats:
                model.cam_quat[cid] = quat
                mj.mj_camlight(model, data)
                self.renderer.update_scene(data, camera=cid)
                atlas.append(self.renderer.render().copy())
        finally:
            model.cam_quat[cid], model.cam_fovy[cid] = saved_quat, saved_fovy
            model.vis.headlight.diffuse[:] = saved_headlight
            mj.mj_camlight(model, data)
            if segmentation:
                self.renderer.disable_segmentation_rendering()
        return np.concatenate(atlas, axis=1)

    def render(self, data: object) -> np.ndarray:
        """(H, W, 3) uint8 fisheye image of the current state (``data`` after mj_forward)."""
        atlas = self._faces(data, segmentation=False)
        return self._cv2.remap(atlas, self.map_x, self.map_y, self._cv2.INTER_LINEAR, borderValue=(0, 0, 0))

    def object_mask(self, data: object, geom_id: int) -> np.ndarray:
        """(H, W) bool: the pixels where geom ``geom_id`` is visible (occlusions included)."""
        atlas = self._faces(data, segmentation=True)
        ids = np.where(atlas[..., 1] == self._mj.mjtObj.mjOBJ_GEOM, atlas[..., 0], -1).astype(np.float32)
        remapped = self._cv2.remap(ids, self.map_x, self.map_y, self._cv2.INTER_NEAREST, borderValue=-1)
        return remapped == geom_id

    def close(self) -> None:
        self.renderer.close()


def mask_box(mask: np.ndarray, min_pixels: int = 4) -> np.ndarray | None:
    """(x_min, y_min, x_max, y_max) px of a mask's pixels, or None below ``min_pixels``."""
    ys, xs = np.nonzero(mask)
    if len(xs) < min_pixels:
        return None
    return np.array([xs.min(), ys.min(), xs.max() + 1, ys.max() + 1], dtype=float)
