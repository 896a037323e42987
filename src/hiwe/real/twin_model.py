"""The MJCF of the real cell's twin: the Piper built from its DH table and joint limits, its gripper, the table and
the camera at the calibrated pose.

The arm's bodies follow :data:`hiwe.real.kinematics.PIPER_DH` exactly (link ``i``'s body sits at
``RotX(alpha_i) TransX(a_i) TransZ(d_i) RotZ(theta_i)`` in its parent's frame and turns about its own z axis), so
the twin's flange and TCP are :meth:`hiwe.real.kinematics.PiperKinematics.frames` of the same joints (a test checks
it to 1e-9 m). Collision shapes are primitives: a capsule along each link, a box palm, two box fingers sliding
along the flange's x axis (the finger-closing axis of :class:`hiwe.real.execute.RealMotionConfig`), their pads'
centre at the TCP. Frames: the arm's base frame is the model's world frame, table top at z = 0, metres.
"""

from __future__ import annotations

import numpy as np

from hiwe.geometry.rotations import mat_to_quat
from hiwe.real.kinematics import PIPER_DH, PiperKinematics

#: Link capsule radii, metres, links 1..6.
LINK_RADII = (0.05, 0.04, 0.035, 0.03, 0.03, 0.03)
#: Finger box half sizes (closing axis, width, length), metres; the fingertips reach this far beyond the TCP.
FINGER_HALF = (0.006, 0.012, 0.025)
FINGERTIP_BEYOND_TCP = 0.008
#: Collision classes: the arm collides with the scene, not with itself; the scene with everything.
ARM_CONTACT = 'contype="2" conaffinity="1"'
SCENE_CONTACT = 'contype="1" conaffinity="3"'


def _fmt(v) -> str:
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def _rot_x(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def link_offset(i: int) -> tuple[np.ndarray, np.ndarray]:
    """Position (3,) and rotation (3, 3) of link ``i``'s (0-based) body in its parent's frame at joint angle 0."""
    alpha, a, theta, d = PIPER_DH[i]
    Rx = _rot_x(alpha)
    return Rx @ np.array([a, 0.0, d]), Rx @ _rot_z(theta)


def piper_xml(kin: PiperKinematics, rgba: str = "0.82 0.82 0.84 1", tool: str = "") -> str:
    """The arm's bodies (``link1`` .. ``link6``, joints ``joint1`` .. ``joint6``, the gripper's ``finger_left`` /
    ``finger_right`` slides ``finger_joint_l`` / ``finger_joint_r``, site ``tcp``) as MJCF under the world body;
    ``tool``: MJCF placed on the flange (``link6``), e.g. :func:`charuco_tool`'s board."""
    lim = kin.limits
    out = [f'<geom name="base" type="cylinder" size="0.06 0.0575" pos="0 0 0.0575" rgba="{rgba}" {ARM_CONTACT}/>']
    closing = []
    for i in range(6):
        pos, R = link_offset(i)
        out.append(f'<body name="link{i + 1}" pos="{_fmt(pos)}" quat="{_fmt(mat_to_quat(R))}">')
        out.append(f'<joint name="joint{i + 1}" type="hinge" axis="0 0 1" range="{_fmt(lim[i])}" limited="true" '
                   f'damping="1" armature="0.1"/>')
        out.append('<inertial pos="0 0 0" mass="0.5" diaginertia="0.001 0.001 0.001"/>')
        if i < 5:
            child, _ = link_offset(i + 1)
            if np.linalg.norm(child) > 1e-3:
                out.append(f'<geom type="capsule" fromto="0 0 0 {_fmt(child)}" size="{LINK_RADII[i]}" '
                           f'rgba="{rgba}" {ARM_CONTACT}/>')
            else:
                out.append(f'<geom type="sphere" size="{LINK_RADII[i]}" rgba="{rgba}" {ARM_CONTACT}/>')
        closing.append("</body>")
    # link 6 is the flange: palm, fingers, TCP
    tcp = kin.tcp_offset_m
    fx, fy, fz = FINGER_HALF
    fc = tcp + FINGERTIP_BEYOND_TCP - fz  # finger box centre along the flange's z
    palm_top = fc - fz
    dark = "0.15 0.15 0.17 1"
    out.append(f'<geom name="palm" type="box" size="0.04 0.02 {palm_top / 2:.5f}" pos="0 0 {palm_top / 2:.5f}" '
               f'rgba="{dark}" {ARM_CONTACT}/>')
    for side, sign in (("l", 1), ("r", -1)):
        out.append(f'<body name="finger_{side}" pos="0 0 {fc:.5f}">')
        out.append(f'<joint name="finger_joint_{side}" type="slide" axis="{sign} 0 0" range="0 0.036" limited="true" '
                   f'damping="1"/>')
        out.append('<inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>')
        out.append(f'<geom name="finger_{side}" type="box" size="{fx} {fy} {fz}" pos="{sign * fx} 0 0" '
                   f'rgba="{dark}" friction="1.5 0.05 0.001" {ARM_CONTACT}/>')
        out.append("</body>")
    out.append(f'<site name="tcp" pos="0 0 {tcp:.5f}" size="0.004"/>')
    out.append(tool)
    return "\n".join(out + closing)


def camera_xml(T_base_camera: np.ndarray, fovy_deg: float) -> str:
    """The ``realsense`` camera at ``T_base_camera`` ((4, 4) camera-to-base, OpenCV axes: z forward, y down)."""
    T = np.asarray(T_base_camera, dtype=float)
    R_mj = T[:3, :3] @ np.diag([1.0, -1.0, -1.0])  # MuJoCo cameras look along -z with y up
    return f'<camera name="realsense" pos="{_fmt(T[:3, 3])}" quat="{_fmt(mat_to_quat(R_mj))}" fovy="{fovy_deg:.6g}"/>'


def default_camera_pose() -> np.ndarray:
    """(4, 4) the twin's camera when no cell file is given: 0.58 m in front of the base and 0.55 m above the
    table, looking back down at (0.26, 0, 0) (the workspace "from above", the arm behind the objects)."""
    eye, at = np.array([0.58, 0.0, 0.55]), np.array([0.26, 0.0, 0.0])
    z = (at - eye) / np.linalg.norm(at - eye)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.c_[x, np.cross(z, x), z]
    T[:3, 3] = eye
    return T


def charuco_tool(spec, T_flange_board: np.ndarray, px_per_square: int = 60) -> tuple[str, str, dict[str, bytes]]:
    """A printed ChArUco board (``spec``: :class:`hiwe.real.calibration.CharucoSpec`) held at ``T_flange_board``
    ((4, 4), the board's frame in the flange's: origin at the board's first corner, x along its columns, y along its
    rows, its printed side toward -z, as OpenCV's board model): (tool MJCF, asset MJCF, asset files)."""
    import cv2

    img = spec.image(px_per_square)
    ok, png = cv2.imencode(".png", np.repeat(img[..., None], 3, axis=2))
    assert ok
    w, h = spec.squares_x * spec.square_m, spec.squares_y * spec.square_m
    T = np.asarray(T_flange_board, dtype=float)
    # one quad, both windings (visible from either side); texture (u, v) = (x / w, y / h), image row 0 at y = 0
    vertex = f"0 0 0  {w} 0 0  {w} {h} 0  0 {h} 0"
    tex = "0 0  1 0  1 1  0 1"
    asset = (f'<texture name="charuco" type="2d" file="charuco.png"/>'
             f'<material name="charuco" texture="charuco" specular="0" shininess="0" emission="1"/>'
             f'<mesh name="charuco" vertex="{vertex}" texcoord="{tex}" face="0 1 2  0 2 3  0 2 1  0 3 2" '
             f'inertia="shell"/>')
    tool = (f'<geom name="charuco" type="mesh" mesh="charuco" material="charuco" pos="{_fmt(T[:3, 3])}" '
            f'quat="{_fmt(mat_to_quat(T[:3, :3]))}" contype="0" conaffinity="0" mass="0"/>')
    return tool, asset, {"charuco.png": png.tobytes()}


def cell_xml(kin: PiperKinematics, T_base_camera: np.ndarray, fovy_deg: float, size: tuple[int, int],
             scene: str = "", tool: str = "", asset: str = "") -> str:
    """The whole twin: table (top at z = 0), light, camera, the arm (``tool`` on its flange), ``scene`` (the task's
    bodies, MJCF) and ``asset`` (textures, meshes)."""
    w, h = size
    return f"""<mujoco model="piper_cell_twin">
<compiler angle="radian" autolimits="true"/>
<asset>{asset}</asset>
<option timestep="0.002" gravity="0 0 -9.81" cone="elliptic" impratio="10"/>
<visual><global offwidth="{max(w, 640)}" offheight="{max(h, 480)}"/><quality shadowsize="0"/></visual>
<default><geom friction="1 0.01 0.001" solref="0.004 1"/></default>
<worldbody>
<light pos="0.3 0.3 1.5" dir="0 -0.2 -1" diffuse="0.8 0.8 0.8"/>
<light pos="0.6 -0.4 1.2" dir="-0.3 0.3 -1" diffuse="0.4 0.4 0.4"/>
<geom name="table" type="box" size="0.6 0.6 0.02" pos="0.3 0 -0.02" rgba="0.55 0.45 0.35 1" {SCENE_CONTACT}/>
{camera_xml(T_base_camera, fovy_deg)}
{piper_xml(kin, tool=tool)}
{scene}
</worldbody>
</mujoco>"""


__all__ = ["ARM_CONTACT", "FINGER_HALF", "SCENE_CONTACT", "camera_xml", "cell_xml", "charuco_tool",
           "default_camera_pose", "link_offset", "piper_xml"]
