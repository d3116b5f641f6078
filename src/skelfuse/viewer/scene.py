"""The 3D scene of the viewer: every camera's skeletons, the fused people, the ground truth,
the cameras' frusta, the floor grid and the world axes.

Every layer is drawn as batched scene nodes (a point cloud for the joints, one set of line
segments for the bones) whose arrays are replaced each frame: a handful of messages per
frame whatever the number of people, about 1 ms of work, where a node per joint would cost
tens of milliseconds. Positions are metres in the world frame (right-handed, y up; the
scene's up direction is +y).

Colours: each camera its own, its inferred joints and their bones faded toward the
background (the tracking state as opacity) and untracked joints left out; the fused people
with left and right in different colours (thesis §3.2.10) and the centre line between, each
labelled with its id; the ground truth green.
"""

from __future__ import annotations

import numpy as np

from ..model.calibration import Calibration
from ..model.skeletons import SkeletonDefinition
from .playback import CameraView, FrameView

__all__ = ["CAMERA_COLOURS", "FIELDS_OF_VIEW", "Scene", "frustum_pose"]

#: Camera colours, in camera order (then round again): none near the fused skeleton's red
#: and blue or the truth's green.
CAMERA_COLOURS = ((255, 127, 14), (148, 103, 189), (23, 190, 207), (140, 86, 75),
                  (227, 119, 194), (188, 189, 34), (127, 127, 127), (200, 160, 0))
#: The fused skeleton's colours by side.
SIDE_COLOURS = {"left": (220, 50, 47), "right": (38, 110, 220), "centre": (40, 40, 40)}
TRUTH_COLOUR = (44, 160, 44)
#: How far an inferred joint is faded toward the background (0: not at all, 1: gone).
INFERRED_FADE = 0.65
BACKGROUND = np.array([255, 255, 255], np.float64)
#: The depth camera's vertical field of view (radians) and aspect ratio, by the skeleton
#: its SDK reports (Kinect v1 depth 57°×43°, v2 70.6°×60°, Azure Kinect NFOV 75°×65°).
FIELDS_OF_VIEW = {"kinect1": (np.radians(43.0), 57.0 / 43.0),
                  "kinect2": (np.radians(60.0), 70.6 / 60.0),
                  "azure": (np.radians(65.0), 75.0 / 65.0)}
JOINT_SIZE = 0.022  # m
BONE_WIDTH = 0.006  # m
FUSED_JOINT_SIZE = 0.04
FUSED_BONE_WIDTH = 0.018
TRUTH_JOINT_SIZE = 0.03
TRUTH_BONE_WIDTH = 0.01
LABEL_RISE = 0.25  # m above the person's highest joint


def frustum_pose(world_from_camera: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The frustum's orientation (quaternion w x y z) and position (m) in the world for a
    camera whose frame is skelfuse's (x to the sensor's left, y up, z out of the lens): the
    frustum is drawn in the OpenCV convention (x right, y down, z out), a half turn about
    the lens axis away."""
    from scipy.spatial.transform import Rotation

    rotation = world_from_camera[:3, :3] @ np.diag([-1.0, -1.0, 1.0])
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z]), world_from_camera[:3, 3].copy()


def _faded(colour, fade: float) -> np.ndarray:
    return np.asarray(colour, np.float64) * (1 - fade) + BACKGROUND * fade


class _Layer:
    """A point cloud and a set of bones, updated together (hidden while empty)."""

    def __init__(self, server, name: str, joint_size: float, bone_width: float) -> None:
        empty = np.zeros((1, 3), np.float32)
        self.joints = server.scene.add_point_cloud(
            f"{name}/joints", empty, (0, 0, 0), point_size=joint_size, point_shape="circle",
            precision="float32", visible=False)
        self.bones = server.scene.add_line_segments(
            f"{name}/bones", np.zeros((1, 2, 3), np.float32), (0, 0, 0),
            thickness=bone_width, visible=False)
        self.shown = (False, False)  # (joints, bones) visible: set only on a change

    def update(self, points: np.ndarray, colours: np.ndarray, segments: np.ndarray,
               segment_colours: np.ndarray) -> None:
        """``points`` ``(N, 3)`` m and ``colours`` ``(N, 3)`` 0–255; ``segments``
        ``(M, 2, 3)`` m and ``segment_colours`` ``(M, 3)``."""
        if len(points):
            self.joints.points = points.astype(np.float32)
            self.joints.colors = colours.astype(np.uint8)
        if len(segments):
            self.bones.points = segments.astype(np.float32)
            self.bones.colors = np.repeat(segment_colours[:, np.newaxis], 2,
                                          axis=1).astype(np.uint8)
        shown = (bool(len(points)), bool(len(segments)))
        if shown != self.shown:
            self.joints.visible, self.bones.visible = shown
            self.shown = shown

    @property
    def joints_drawn(self) -> int:
        """Joints on screen now."""
        return len(self.joints.points) if self.shown[0] else 0


def _skeleton_arrays(positions: np.ndarray, skeleton: SkeletonDefinition,
                     joint_colours: np.ndarray, shown: np.ndarray | None = None):
    """The points, colours, bone segments and bone colours of ``(N, J, 3)`` skeletons.

    ``joint_colours`` ``(N, J, 3)``; ``shown`` ``(N, J)`` bool, the joints to draw (default:
    the finite ones). A bone is drawn where both ends are, in its child's colour."""
    finite = np.isfinite(positions).all(axis=-1)
    shown = finite if shown is None else shown & finite
    bones = skeleton.bones
    both = shown[:, bones[:, 0]] & shown[:, bones[:, 1]]  # (N, M)
    people, which = np.nonzero(both)
    segments = np.stack([positions[people, bones[which, 0]],
                         positions[people, bones[which, 1]]], axis=1)
    return (positions[shown], joint_colours[shown], segments,
            joint_colours[people, bones[which, 1]])


class Scene:
    """The viewer's scene on a ``viser.ViserServer`` (see the module).

    ``fused_skeleton`` is the fused people's; ``truth_skeleton`` the ground truth's (None:
    no truth layer). Cameras get their nodes when first drawn.
    """

    def __init__(self, server, fused_skeleton: SkeletonDefinition,
                 truth_skeleton: SkeletonDefinition | None = None) -> None:
        self.server = server
        self.fused_skeleton = fused_skeleton
        self.truth_skeleton = truth_skeleton
        server.scene.set_up_direction("+y")
        server.scene.add_grid("/floor", width=10.0, height=10.0, plane="xz",
                              cell_size=0.5, section_size=1.0, position=(0.0, 0.0, 0.0))
        server.scene.add_frame("/world", axes_length=0.4, axes_radius=0.012)
        # every camera's skeletons in one batched layer; a hidden camera is left out of it
        self.cameras = _Layer(server, "/cameras", JOINT_SIZE, BONE_WIDTH)
        self.visible: dict[str, bool] = {}
        self.order: list[str] = []
        self.camera_joints: dict[str, int] = {}  # joints of each camera drawn last
        self.frusta: dict[str, object] = {}
        self._calibration: Calibration | None = None
        self.fused = _Layer(server, "/fused", FUSED_JOINT_SIZE, FUSED_BONE_WIDTH)
        self.set_fused_skeleton(fused_skeleton)
        self.truth = (None if truth_skeleton is None else
                      _Layer(server, "/truth", TRUTH_JOINT_SIZE, TRUTH_BONE_WIDTH))
        self._labels: list[object] = []
        self.drawn: FrameView | None = None
        self.rig_centre = np.array([0.0, 1.0, 0.0])  # m: where the view looks first
        self.rig_radius = 3.0  # m

    def set_fused_skeleton(self, skeleton: SkeletonDefinition) -> None:
        """The fused people's skeleton (live: known once fusion starts)."""
        self.fused_skeleton = skeleton
        self._side_colours = np.array([SIDE_COLOURS.get(s, SIDE_COLOURS["centre"])
                                       for s in skeleton.sides], np.float64)

    # ----- cameras ----------------------------------------------------------------------
    def add_camera(self, name: str) -> None:
        """Give camera ``name`` its colour (in the order cameras come)."""
        if name not in self.visible:
            self.order.append(name)
            self.visible[name] = True

    def colour(self, name: str) -> tuple[int, int, int]:
        """Camera ``name``'s colour."""
        return CAMERA_COLOURS[self.order.index(name) % len(CAMERA_COLOURS)]

    def show_camera(self, name: str, shown: bool) -> None:
        """Show or hide camera ``name``'s skeletons (at once: the frame is drawn again)."""
        self.add_camera(name)
        self.visible[name] = bool(shown)
        if self.drawn is not None:
            self.draw(self.drawn)

    def set_calibration(self, calibration: Calibration | None,
                        skeletons: dict[str, SkeletonDefinition]) -> None:
        """Draw each calibrated camera's frustum and name (``skeletons``: each camera's,
        for its field of view), and start the view looking at the middle of the rig; once
        per calibration."""
        if calibration is None or calibration is self._calibration:
            return
        self._calibration = calibration
        positions = np.array([calibration.camera(n).world_from_camera[:3, 3]
                              for n in calibration.cameras if n in skeletons])
        if len(positions):
            self.rig_centre = np.array([positions[:, 0].mean(), 1.0, positions[:, 2].mean()])
            spread = float(np.linalg.norm(positions[:, [0, 2]] - self.rig_centre[[0, 2]],
                                          axis=1).max())
            self.rig_radius = max(spread, 1.5)
            initial = self.server.initial_camera
            initial.look_at = self.rig_centre
            initial.position = self.rig_centre + np.array([0.35, 0.6, 1.0]) * self.rig_radius
        for name in calibration.cameras:
            if name not in skeletons:
                continue
            self.add_camera(name)
            fov, aspect = FIELDS_OF_VIEW.get(skeletons[name].name, FIELDS_OF_VIEW["kinect2"])
            wxyz, position = frustum_pose(calibration.camera(name).world_from_camera)
            self.frusta[name] = self.server.scene.add_camera_frustum(
                f"/frusta/{name}", fov=fov, aspect=aspect, scale=0.25, thickness=0.01,
                color=self.colour(name), wxyz=wxyz, position=position)
            self.server.scene.add_label(f"/frusta/{name}/name", name,
                                        position=(0.0, -0.18, 0.0))

    # ----- frames -----------------------------------------------------------------------
    def draw(self, view: FrameView) -> None:
        """Show one tick (:class:`~skelfuse.viewer.playback.FrameView`)."""
        with self.server.atomic():
            self._draw_cameras(view.cameras)
            colours = np.broadcast_to(self._side_colours, view.fused.shape)
            self.fused.update(*_skeleton_arrays(view.fused.astype(np.float64),
                                                self.fused_skeleton, colours))
            self._draw_labels(view.fused, view.fused_ids)
            if self.truth is not None:
                truth = (np.zeros((0, self.truth_skeleton.n_joints, 3)) if view.truth is None
                         else view.truth)
                colours = np.broadcast_to(np.array(TRUTH_COLOUR, np.float64), truth.shape)
                self.truth.update(*_skeleton_arrays(truth, self.truth_skeleton, colours))
        self.drawn = view

    def _draw_cameras(self, cameras: dict[str, CameraView]) -> None:
        """Every shown camera's skeletons, as one point cloud and one set of bones (the
        cameras of one skeleton stacked, so that numpy runs once per skeleton)."""
        groups: dict[str, list] = {}
        self.camera_joints = {}
        for name, camera in cameras.items():
            self.add_camera(name)
            if not self.visible[name]:
                continue
            self.camera_joints[name] = int((camera.states > 0).sum())
            colour = np.array(self.colour(name), np.float64)
            colours = np.where((camera.states >= 2)[..., np.newaxis], colour,
                               _faded(colour, INFERRED_FADE))
            groups.setdefault(camera.skeleton.name, []).append((camera, colours))
        parts = []
        for members in groups.values():
            skeleton = members[0][0].skeleton
            positions = np.concatenate([camera.positions for camera, _ in members])
            states = np.concatenate([camera.states for camera, _ in members])
            colours = np.concatenate([colours for _, colours in members])
            parts.append(_skeleton_arrays(positions, skeleton, colours, shown=states > 0))
        if not parts:
            self.cameras.update(*_nothing())
            return
        self.cameras.update(*(np.concatenate([part[k] for part in parts]) for k in range(4)))

    def _draw_labels(self, fused: np.ndarray, ids: np.ndarray) -> None:
        for k, (person, person_id) in enumerate(zip(fused, ids, strict=True)):
            finite = np.isfinite(person).all(axis=-1)
            if not finite.any():
                continue
            top = person[finite][np.argmax(person[finite, 1])]
            position = (float(top[0]), float(top[1]) + LABEL_RISE, float(top[2]))
            text = f"person {int(person_id)}"
            if k == len(self._labels):
                self._labels.append(self.server.scene.add_label(
                    f"/fused/label{k}", text, position=position))
            label = self._labels[k]
            if label.text != text:
                label.text = text
            if np.abs(np.subtract(label.position, position)).max() > 0.01:
                label.position = position  # (a move under a centimetre is not worth a message)
            if not label.visible:
                label.visible = True
        for label in self._labels[len(ids):]:
            if label.visible:
                label.visible = False

    def people_centres(self) -> dict[int, np.ndarray]:
        """Each fused person's centre (mean of its joints, m) in the frame drawn last."""
        if self.drawn is None:
            return {}
        centres = {}
        for person, person_id in zip(self.drawn.fused, self.drawn.fused_ids, strict=True):
            finite = np.isfinite(person).all(axis=-1)
            if finite.any():
                centres[int(person_id)] = person[finite].mean(axis=0).astype(np.float64)
        return centres


def _nothing():
    return (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2, 3)), np.zeros((0, 3)))
