"""MJCF builder: a world description (data) -> MuJoCo model. No stepping or rendering here.

The world: a table whose top is z = 0 (world = table frame, x to the robot's right, y away from the robot base
line), blocks with ArUco plates on their faces, cameras with RealSense-like intrinsics, and either two mocap
human hands (demonstrations) or two Cartesian-driven grippers (robot trials): a parallel two-finger gripper on
the left arm (Robotiq-like) and a three-finger hand on the right arm (Barrett-like).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import mujoco
import numpy as np

from lerobot_env_gfvla.blocks import COLORS, SHAPES, BlockSpec, MarkerFace, marker_pose_in_entity
from lerobot_env_gfvla.geometry import quat_from_rpy

ARUCO_DICT_NAME = "DICT_4X4_100"
TEX_PX = 64  # marker texture side: 8 cells of 8 px (6 marker cells + 1 white margin cell each side)
REF_WIDTH, REF_HEIGHT = 640, 480
FINGER_MAX = 0.045  # half-opening of a fully open gripper (m): 9 cm between the pads
FINGER_MIN = 0.003  # pads never meet, so no self-contact when closing on nothing
# The palm proxy is barely wider than a block: a wider palm hides the held block's side markers from the
# oblique camera (35 deg elevation) and its neighbours' top markers from the top camera.
HAND_PALM_HALF = (0.028, 0.03, 0.012)
ARMS = ("left", "right")


@dataclass(frozen=True)
class CameraSpec:
    """A pinhole camera: pose by position + look-at point, intrinsics fx = fy at the 640x480 reference size."""

    name: str
    pos: tuple[float, float, float]
    lookat: tuple[float, float, float]
    up_hint: tuple[float, float, float] = (0.0, 1.0, 0.0)
    f_ref: float = 615.0  # RealSense D435 colour stream at 640x480
    depth: bool = False  # whether recordings keep its depth

    def axes(self) -> tuple[np.ndarray, np.ndarray]:
        fwd = np.subtract(self.lookat, self.pos)
        fwd = fwd / np.linalg.norm(fwd)
        up = np.asarray(self.up_hint, float)
        x = np.cross(fwd, up)
        if np.linalg.norm(x) < 1e-6:
            x = np.cross(fwd, (0.0, 0.0, 1.0))
        x /= np.linalg.norm(x)
        y = np.cross(x, fwd)
        return x, y  # MuJoCo camera axes: x = image right, y = image up, looks along -z

    @property
    def fovy_deg(self) -> float:
        return float(np.degrees(2 * np.arctan(REF_HEIGHT / 2 / self.f_ref)))

    def intrinsics(self, width: int, height: int) -> dict:
        # MuJoCo's fovy is vertical and pixels are square; scale fx with the render height.
        f = (height / 2) / np.tan(np.radians(self.fovy_deg) / 2)
        return {
            "width": width,
            "height": height,
            "fx": f,
            "fy": f,
            "cx": (width - 1) / 2,
            "cy": (height - 1) / 2,
            "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
        }

    def T_world_camera(self) -> np.ndarray:
        """Camera pose in the world, OpenCV camera frame (x right, y down, z forward)."""
        x, y = self.axes()
        t = np.eye(4)
        t[:3, 0], t[:3, 1], t[:3, 2] = x, -y, np.cross(x, -y)
        t[:3, 3] = self.pos
        return t


DEFAULT_CAMERAS = (
    CameraSpec("top", (0.0, -0.06, 0.95), (0.0, -0.06, 0.0), up_hint=(0.0, 1.0, 0.0), depth=True),
    # Both views are RGB-D (RealSense-like): depth-aided marker poses have no PnP range bias, and the oblique
    # view sees the side markers of a block whose top the hand covers.
    CameraSpec("oblique", (0.0, -0.85, 0.65), (0.0, 0.05, 0.0), up_hint=(0.0, 0.0, 1.0), depth=True),
)


@dataclass
class BlockPlacement:
    block: BlockSpec
    pos: tuple[float, float, float]
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class WorldSpec:
    blocks: list[BlockPlacement]
    agents: Literal["hands", "grippers"]
    cameras: tuple[CameraSpec, ...] = DEFAULT_CAMERAS
    shadowsize: int = 256  # the shadow pass dominates CPU rendering cost; 256 keeps soft, cheap shadows
    block_markers: bool = True  # False: plain coloured blocks (the palms keep their markers)
    agent_start: dict[str, tuple[float, ...]] = field(
        default_factory=lambda: {
            "left": (-0.3, -0.31, 0.14, 0.0, 0.0, 0.0),
            "right": (0.3, -0.31, 0.14, 0.0, 0.0, 0.0),
        }
    )


@dataclass(frozen=True)
class Marker:
    id: int
    entity: str
    kind: str
    label: str
    size_m: float  # black square side
    T_entity_marker: np.ndarray
    geom: str


def _v(a) -> str:
    return " ".join(f"{float(x):.6g}" for x in a)


def _face_frame(face: MarkerFace) -> tuple[np.ndarray, np.ndarray]:
    t = marker_pose_in_entity(face)
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(t[:3, :3]).as_quat()
    return t[:3, 3], np.array([w, x, y, z])


def _plate_mesh(side: float) -> str:
    h, th = side / 2, 0.0005
    verts = [
        (-h, -h, 0),
        (h, -h, 0),
        (h, h, 0),
        (-h, h, 0),
        (-h, -h, -th),
        (h, -h, -th),
        (h, h, -th),
        (-h, h, -th),
    ]
    # Texture v = 0 is the first texture row (image top): the marker's +y edge gets v = 0.
    tex = [(0, 1), (1, 1), (1, 0), (0, 0)] * 2
    faces = [(0, 1, 2), (0, 2, 3), (4, 6, 5), (4, 7, 6)]
    return (
        f'<mesh name="plate_{int(side * 1e4)}" vertex="{_v(np.ravel(verts))}" '
        f'texcoord="{_v(np.ravel(tex))}" face="{_v(np.ravel(faces))}"/>'
    )


class _Builder:
    def __init__(self):
        self.assets: list[str] = []
        self.markers: list[Marker] = []
        self.plate_sizes: set[float] = set()

    def marker_geom(self, entity: str, kind: str, label: str, face: MarkerFace) -> str:
        mid = len(self.markers)
        name = f"marker_{mid}"
        self.plate_sizes.add(face.plate_m)
        self.assets.append(
            f'<texture name="{name}" type="2d" builtin="flat" width="{TEX_PX}" height="{TEX_PX}" rgb1="1 1 '
            '1"/>'
        )
        self.assets.append(f'<material name="{name}" texture="{name}" specular="0.1"/>')
        self.markers.append(
            Marker(mid, entity, kind, label, face.plate_m * 6 / 8, marker_pose_in_entity(face), name)
        )
        pos, quat = _face_frame(face)
        return (
            f'<geom name="{name}" type="mesh" mesh="plate_{int(face.plate_m * 1e4)}" material="{name}" '
            f'pos="{_v(pos)}" quat="{_v(quat)}" contype="0" conaffinity="0" mass="0" group="1"/>'
        )


def _block_xml(b: _Builder, p: BlockPlacement, markers: bool = True) -> str:
    shape = SHAPES[p.block.shape]
    rgba = (*COLORS[p.block.color], 1.0)
    name = p.block.id
    if shape.mesh is None:
        geom = f'<geom name="{name}_geom" type="box" size="{_v(shape.half)}"'
    else:
        asset = f'<mesh name="{shape.name}_mesh" vertex="{_v(np.ravel(shape.mesh))}"/>'
        if asset not in b.assets:  # one mesh per shape, shared by all blocks of that shape
            b.assets.append(asset)
        geom = f'<geom name="{name}_geom" type="mesh" mesh="{shape.name}_mesh"'
    geom += f' rgba="{_v(rgba)}" mass="{shape.mass}" class="block"/>'
    # The plates are massless and never collide: without them the block moves exactly as with them.
    plates = "".join(b.marker_geom(name, "object", shape.name, f) for f in shape.faces) if markers else ""
    return (
        f'<body name="{name}" pos="{_v(p.pos)}" quat="{_v(quat_from_rpy(p.rpy))}">'
        f'<freejoint name="{name}_free"/>{geom}{plates}</body>'
    )


def _hand_xml(b: _Builder, arm: str, start) -> str:
    hx, hy, hz = HAND_PALM_HALF
    skin = "0.87 0.7 0.58 1"
    fingers = "".join(
        f'<geom type="capsule" fromto="{x:.3f} {hy:.3f} 0 {x:.3f} {hy + 0.07:.3f} -0.01" size="0.009" '
        f'rgba="{skin}" class="ghost"/>'
        for x in (-0.021, -0.007, 0.007, 0.021)
    )
    tx = -1 if arm == "right" else 1  # thumbs point inward
    thumb = f'<geom type="capsule" fromto="{tx * hx:.3f} -0.01 0 {tx * (hx + 0.045):.3f} 0.03 -0.015" size="0.01" rgba="{skin}" class="ghost"/>'
    face = MarkerFace((0, 0, hz + 0.0003), (0, 0, 1), (0, 1, 0), 0.048)
    plate = b.marker_geom(f"{arm}_hand", "hand", "hand", face)
    return (
        f'<body name="{arm}_hand" mocap="true" pos="{_v(start[:3])}" quat="{_v(quat_from_rpy(start[3:6]))}">'
        f'<geom type="box" size="{hx} {hy} {hz}" rgba="{skin}" class="ghost"/>{fingers}{thumb}{plate}'
        f'<site name="{arm}_hand_site" size="0.005" group="4"/></body>'
    )


def _gripper_xml(arm: str, start) -> str:
    """A floating gripper whose body frame is the TCP (between the finger pads). Fingers slide along its y axis."""
    base = (
        f'<body name="{arm}_gripper" pos="{_v(start[:3])}" quat="{_v(quat_from_rpy(start[3:6]))}" '
        'gravcomp="1">'
        f'<freejoint name="{arm}_gripper_free"/><site name="{arm}_tcp" size="0.004" rgba="1 0 0 1" '
        'group="4"/>'
        '<inertial pos="0 0 0.08" mass="0.8" diaginertia="0.003 0.003 0.002"/>'
    )
    if arm == "left":  # parallel two-finger (Robotiq-like)
        body = (
            '<geom type="box" pos="0 0 0.07" size="0.025 0.06 0.014" rgba="0.15 0.15 0.17 1" class="robot"/>'
            '<geom type="cylinder" pos="0 0 0.11" size="0.035 0.027" rgba="0.3 0.3 0.32 1" class="robot"/>'
        )
        fingers = [("a", 0.0, 1), ("b", 0.0, -1)]
        pad_half = (0.011, 0.005, 0.016)
    else:  # three-finger (Barrett-like): one finger on +y against two on -y
        body = (
            '<geom type="cylinder" pos="0 0 0.075" size="0.045 0.018" rgba="0.75 0.75 0.78 1" class="robot"/>'
            '<geom type="cylinder" pos="0 0 0.115" size="0.035 0.025" rgba="0.3 0.3 0.32 1" class="robot"/>'
        )
        fingers = [("a", 0.0, 1), ("b", 0.022, -1), ("c", -0.022, -1)]
        pad_half = (0.008, 0.005, 0.016)
    out = [base, body]
    for name, x, side in fingers:
        px, py, pz = pad_half
        out.append(
            f'<body name="{arm}_finger_{name}" pos="{x} 0 0" gravcomp="1">'
            f'<joint name="{arm}_finger_{name}" type="slide" axis="0 {side} 0" range="{FINGER_MIN} '
            f'{FINGER_MAX}" '
            f'damping="2" armature="0.01"/>'
            f'<geom name="{arm}_pad_{name}" type="box" pos="0 {side * py} 0" size="{px} {py} {pz}" '
            'class="pad"/>'
            f'<geom type="box" pos="0 {side * (py + 0.004)} 0.04" size="{px} 0.004 0.027" rgba="0.2 0.2 0.22 '
            '1" class="robot"/>'
            '<inertial pos="0 0 0.02" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/></body>'
        )
    out.append("</body>")
    return "".join(out)


def build_xml(spec: WorldSpec) -> tuple[str, list[Marker]]:
    b = _Builder()
    bodies = [_block_xml(b, p, spec.block_markers) for p in spec.blocks]
    cams = []
    for c in spec.cameras:
        x, y = c.axes()
        cams.append(
            f'<camera name="{c.name}" pos="{_v(c.pos)}" xyaxes="{_v(x)} {_v(y)}" fovy="{c.fovy_deg:.6g}"/>'
        )
    agents, actuators, equality = [], [], []
    for arm in ARMS:
        start = spec.agent_start[arm]
        if spec.agents == "hands":
            agents.append(_hand_xml(b, arm, start))
            for p in spec.blocks:  # carry constraints, switched on at grasp (see README)
                equality.append(
                    f'<weld name="carry_{arm}_{p.block.id}" body1="{arm}_hand" body2="{p.block.id}" '
                    f'active="false" solref="0.01 1"/>'
                )
        else:
            agents.append(
                f'<body name="{arm}_target" mocap="true" pos="{_v(start[:3])}" '
                f'quat="{_v(quat_from_rpy(start[3:6]))}"/>'
            )
            agents.append(_gripper_xml(arm, start))
            equality.append(
                f'<weld name="{arm}_drive" body1="{arm}_target" body2="{arm}_gripper" solref="0.01 1"/>'
            )
            for name in ("a", "b") if arm == "left" else ("a", "b", "c"):
                actuators.append(
                    f'<position name="{arm}_finger_{name}" joint="{arm}_finger_{name}" kp="300" '
                    f'ctrlrange="{FINGER_MIN} {FINGER_MAX}" forcerange="-12 12"/>'
                )
    plates = "".join(_plate_mesh(s) for s in sorted(b.plate_sizes))
    xml = f"""<mujoco model="gfvla_blocks">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>
  <visual><quality shadowsize="{spec.shadowsize}" offsamples="0"/><global offwidth="640" offheight="480"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.25 0.25 0.25"/><map znear="0.01" zfar="50"/></visual>
  <default>
    <default class="block"><geom condim="4" friction="1 0.01 0.0001" solref="0.004 1"/></default>
    <default class="robot"><geom condim="3" friction="0.8 0.005 0.0001"/></default>
    <default class="pad"><geom condim="4" friction="1.5 0.02 0.0001" rgba="0.1 0.1 0.1 1" solref="0.004 1"/></default>
    <default class="ghost"><geom contype="0" conaffinity="0" mass="0" group="1"/></default>
  </default>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.62 0.58 0.52" rgb2="0.6 0.56 0.5"/>
    <material name="table" texture="grid" texrepeat="6 4" specular="0.05"/>
    {plates}
    {"".join(b.assets)}
  </asset>
  <worldbody>
    <light name="sun" pos="0.3 -0.3 2.0" dir="-0.15 0.15 -1" directional="true" castshadow="true" diffuse="0.45 0.45 0.45"/>
    <geom name="table" type="box" pos="0 0 -0.02" size="0.6 0.4 0.02" material="table" condim="3" friction="0.8 0.005 0.0001"/>
    {"".join(cams)}
    {"".join(bodies)}
    {"".join(agents)}
  </worldbody>
  <equality>{"".join(equality)}</equality>
  {"<actuator>" + "".join(actuators) + "</actuator>" if actuators else ""}
</mujoco>"""
    return xml, b.markers


def marker_texture(marker_id: int) -> np.ndarray:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, ARUCO_DICT_NAME))
    img = cv2.aruco.generateImageMarker(d, marker_id, TEX_PX * 6 // 8)
    img = cv2.copyMakeBorder(
        img, TEX_PX // 8, TEX_PX // 8, TEX_PX // 8, TEX_PX // 8, cv2.BORDER_CONSTANT, value=255
    )
    return np.repeat(img[:, :, None], 3, axis=2)


def build_model(spec: WorldSpec) -> tuple[mujoco.MjModel, list[Marker]]:
    xml, markers = build_xml(spec)
    model = mujoco.MjModel.from_xml_string(xml)
    # Marker images go straight into the compiled textures: no image files to ship or find.
    for m in markers:
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, m.geom)
        adr = model.tex_adr[tid]
        model.tex_data[adr : adr + TEX_PX * TEX_PX * 3] = marker_texture(m.id).reshape(-1)
    return model, markers
