"""HGM on synthetic tabletop clouds: the selected grasp's geometry, the collision filter, the ablation switches."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from hiwe.errors import ConfigError, GraspError, UnknownNameError
from hiwe.geometry.rotations import gripper_rotation, pose, yaw_of
from hiwe.grasping import GRASP_GENERATORS
from hiwe.grasping.antipodal import AntipodalGenerator
from hiwe.grasping.base import GraspCandidates, GraspRequest
from hiwe.grasping.hgm import HGM, HGMConfig, canonical_yaw
from hiwe.types import Grasp

RED, BLUE, GREEN = (220, 0, 0), (0, 0, 220), (0, 160, 0)
CUBE = ((0.0, 0.0, 0.025), (0.05, 0.05, 0.05))


def face_alignment_deg(closing: np.ndarray, yaw_deg: float = 0.0) -> float:
    """Angle between a closing axis and the nearest side-face normal of a box turned ``yaw_deg``."""
    a = np.deg2rad(yaw_deg)
    normals = np.array([[np.cos(a), np.sin(a), 0.0], [-np.sin(a), np.cos(a), 0.0]])
    return float(np.degrees(np.arccos(np.clip(np.abs(normals @ closing).max(), -1.0, 1.0))))


def assert_frame(T: np.ndarray) -> None:
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-9)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(R[:, 1], np.cross(R[:, 2], R[:, 0]), atol=1e-9)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])


@pytest.mark.parametrize("yaw", [0.0, 30.0])
def test_cube_grasp_is_antipodal_centred_and_right_handed(scenes, yaw):
    center, size = CUBE
    cloud = scenes.boxes((center, size, RED, 0.004, "+x-x+y-y+z", yaw))
    obj = scenes.box_object("cube", center, size, yaw_deg=yaw)
    res = HGM(HGMConfig()).solve(obj, cloud)
    g = res.grasp
    assert isinstance(g, Grasp) and g.object_name == "cube"
    assert_frame(g.pose)
    assert face_alignment_deg(g.pose[:3, 0], yaw) < 10.0
    assert np.linalg.norm(g.pose[:3, 3] - np.asarray(center)) < 0.01
    assert g.width == pytest.approx(0.05, abs=0.004)
    approach_angle = np.degrees(np.arccos(g.pose[:3, 2] @ [0.0, 0.0, -1.0]))
    assert approach_angle <= 45.0 + 1e-6
    assert 0 < g.n_collision_free <= g.n_candidates <= HGMConfig().n_candidates
    assert g.score == pytest.approx(np.linalg.norm(res.candidates.centers[res.selected] - obj.center))
    # Every candidate is a proper frame and none approaches from below.
    R = res.candidates.poses[:, :3, :3]
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert (res.candidates.poses[:, 2, 2] <= 1e-6).all()
    # The same inputs give the same grasp (seeded).
    np.testing.assert_array_equal(HGM(HGMConfig()).grasp(obj, cloud).pose, g.pose)


def test_preferred_approach_is_respected(scenes):
    center, size = CUBE
    cloud = scenes.boxes((center, size, RED))
    obj = scenes.box_object("cube", center, size)
    pref = np.array([1.0, 0.0, -1.0]) / np.sqrt(2.0)
    g = HGM(HGMConfig(approach_cone_deg=25.0)).grasp(obj, cloud, preferred_approach=pref)
    assert np.degrees(np.arccos(g.pose[:3, 2] @ pref)) <= 25.0 + 1e-6
    assert face_alignment_deg(g.pose[:3, 0]) < 10.0


def test_grasp_yaw_is_canonical():
    R = gripper_rotation([0.0, 0.0, -1.0], 150.0)
    T = canonical_yaw(pose(R, [0.1, 0.2, 0.3]))
    assert -90.0 <= yaw_of(T[:3, :3]) <= 90.0
    np.testing.assert_allclose(T[:3, 0], -R[:, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 2], R[:, 2], atol=1e-12)
    assert_frame(T)


# --- collision filter -----------------------------------------------------------------------------------------
def test_filter_rejects_a_grasp_through_the_table_and_accepts_it_raised(scenes):
    cloud = scenes.table_plane()
    hgm = HGM(HGMConfig())
    down = pose(gripper_rotation([0.0, 0.0, -1.0], 0.0), [0.05, 0.05, 0.005])  # fingertips 8 mm into the table
    raised = down.copy()
    raised[2, 3] = 0.05
    tilted_into_table = pose(gripper_rotation([1.0, 0.0, -0.2], 0.0), [0.05, 0.05, 0.02])  # hand below the top
    free = hgm.is_collision_free(np.stack([down, raised, tilted_into_table]), np.full(3, 0.03), cloud)
    assert free.tolist() == [False, True, False]


def test_filter_checks_the_swept_finger_volume_not_the_grasped_object(scenes):
    # A grasp of a 5 cm cube: the cube's own points lie between the fingers and do not count; a neighbour 8 mm
    # beyond a contact lies where a finger opens and closes, and does.
    center, size = CUBE
    cube = scenes.boxes((center, size, RED))
    T = pose(gripper_rotation([0.0, 0.0, -1.0], 90.0), [0.0, 0.0, 0.03])  # closing along world x
    hgm = HGM(HGMConfig())
    assert hgm.is_collision_free(T[None], np.array([0.05]), cube)[0]
    wall = scenes.box_surface((0.025 + 0.008 + 0.01, 0.0, 0.05), (0.02, 0.1, 0.1), BLUE)
    both = scenes.merge(cube, wall)
    assert not hgm.is_collision_free(T[None], np.array([0.05]), both)[0]


def test_without_collision_filter_a_grasp_into_the_table_survives(scenes):
    # A 12 mm-thin plate: grasping at the contacts' height puts the fingertips into the table.
    center, size = (0.0, 0.0, 0.006), (0.06, 0.03, 0.012)
    cloud = scenes.boxes((center, size, BLUE))
    obj = scenes.box_object("plate", center, size)
    on = HGM(HGMConfig()).solve(obj, cloud)
    off = HGM(HGMConfig(collision_filter=False)).solve(obj, cloud)
    check = HGM(HGMConfig())
    assert check.is_collision_free(on.grasp.pose[None], np.array([on.grasp.width]), cloud)[0]
    assert not check.is_collision_free(off.grasp.pose[None], np.array([off.grasp.width]), cloud)[0]
    assert off.grasp.n_collision_free == off.grasp.n_candidates
    assert on.grasp.n_collision_free < on.grasp.n_candidates


@pytest.mark.parametrize("gap", [0.0, 0.008])
def test_cube_beside_a_tall_neighbour_is_not_closed_across_it(scenes, gap):
    center, size = CUBE
    n_center, n_size = (0.025 + gap + 0.02, 0.0, 0.075), (0.04, 0.1, 0.15)
    cube_faces = "+x-x+y-y+z" if gap > 0 else "-x+y-y+z"  # a touching face is not seen
    cloud = scenes.merge(
        scenes.table_plane(),
        scenes.box_surface(center, size, RED, faces=cube_faces),
        scenes.box_surface(n_center, n_size, BLUE, faces="+x-x+y-y+z" if gap > 0 else "+x+y-y+z"),
        without_table_under=[(center, size), (n_center, n_size)],
    )
    obj = scenes.box_object("cube", center, size)
    res = HGM(HGMConfig()).solve(obj, cloud)
    g = res.grasp
    # Closes along y (parallel to the neighbour's face), not along x towards it.
    assert abs(g.pose[:3, 0] @ [1.0, 0.0, 0.0]) < np.cos(np.deg2rad(80.0))
    assert np.linalg.norm(g.pose[:3, 3] - np.asarray(center)) < 0.015
    # No neighbour point between the fingertip pads.
    blue = np.all(cloud.colors == BLUE, axis=1)
    local = (cloud.points[blue] - g.pose[:3, 3]) @ g.pose[:3, :3]
    between = (np.abs(local[:, 0]) <= 0.04) & (np.abs(local[:, 1]) <= 0.0105) & (np.abs(local[:, 2]) <= 0.0135)
    assert not between.any()
    if gap > 0:  # the cube's +x face is visible: x-closing candidates exist and all were rejected
        x_closing = np.abs(res.candidates.poses[:, 0, 0]) > 0.95
        assert x_closing.any() and not (x_closing & res.collision_free).any()


# --- ablations ------------------------------------------------------------------------------------------------
def test_without_points_the_target_guidance_is_lost(scenes):
    size = (0.05, 0.05, 0.05)
    specs = [((0.0, 0.0, 0.025), size, GREEN), ((0.1, 0.0, 0.025), size, BLUE), ((0.3, 0.0, 0.025), size, RED)]
    cloud = scenes.merge(
        scenes.table_plane(half=0.3, center=(0.15, 0.0)),
        *[scenes.box_surface(*s) for s in specs],
        without_table_under=[(s[0], s[1]) for s in specs],
    )
    target = scenes.box_object("red", specs[2][0], size)
    full = HGM(HGMConfig()).grasp(target, cloud)
    blind = HGM(HGMConfig(use_points=False)).solve(target, cloud)
    assert np.linalg.norm(full.pose[:3, 3] - specs[2][0]) < 0.01
    # Without the target's points, "nearest" is measured to the centre of everything above the table
    # (x = 0.15), which picks the middle cube, on its side nearest that centre.
    np.testing.assert_allclose(blind.center[:2], [0.15, 0.0], atol=0.004)
    assert np.all(np.abs(blind.grasp.pose[:2, 3] - specs[1][0][:2]) <= 0.025)
    with pytest.raises(GraspError, match="needs the target"):
        HGM(HGMConfig()).grasp(None, cloud)
    assert HGM(HGMConfig(use_points=False)).grasp(None, cloud).object_name == ""


def test_without_rgb_the_crop_takes_in_a_touching_neighbour(scenes):
    center, size = CUBE
    n_center, n_size = (0.035, 0.0, 0.025), (0.02, 0.05, 0.05)  # touching on +x; cube + neighbour = 7 cm
    cloud = scenes.merge(
        scenes.table_plane(),
        scenes.box_surface(center, size, RED, faces="-x+y-y+z"),
        scenes.box_surface(n_center, n_size, GREEN, faces="+x+y-y+z"),
        without_table_under=[(center, size), (n_center, n_size)],
    )
    obj = scenes.box_object("cube", center, size, n=40, faces="-x+y-y+z")  # points on its visible faces
    rgb = HGM(HGMConfig()).solve(obj, cloud)
    geo = HGM(HGMConfig(use_rgb=False)).solve(obj, cloud)
    green = lambda c: np.all(c.colors == GREEN, axis=1)  # noqa: E731
    assert not green(rgb.target).any() and green(geo.target).any()
    # Geometry alone admits antipodal pairs spanning both objects (7 cm wide); colour keeps them off.
    def widest_pair(target):
        i, j, _ = AntipodalGenerator().pairs(target.points, target.normals, 0.08)
        return np.linalg.norm(target.points[j] - target.points[i], axis=1).max()

    assert widest_pair(rgb.target) < 0.06 and (rgb.candidates.widths < 0.055).all()
    assert widest_pair(geo.target) > 0.065
    # Explicit image colours work as well as the cloud's own.
    image_red = np.array([[200, 10, 10], [150, 0, 0]], dtype=np.uint8)
    red = HGM(HGMConfig()).solve(obj, cloud, object_colors=image_red)
    assert not green(red.target).any()
    # The colours lifted with the object are the default reference, as if they were passed.
    lifted = HGM(HGMConfig()).solve(replace(obj, colors=image_red), cloud)
    np.testing.assert_array_equal(lifted.target.points, red.target.points)
    np.testing.assert_array_equal(lifted.grasp.pose, red.grasp.pose)


def test_random_selection_differs_from_nearest_and_stays_collision_free(scenes):
    center, size = CUBE
    cloud = scenes.boxes((center, size, RED))
    obj = scenes.box_object("cube", center, size)
    nearest = HGM(HGMConfig()).grasp(obj, cloud)
    picks = [HGM(HGMConfig(selection="random", seed=s)).solve(obj, cloud) for s in range(4)]
    assert any(not np.allclose(p.grasp.pose, nearest.pose) for p in picks)
    assert any(p.grasp.score > nearest.score + 1e-3 for p in picks)
    check = HGM(HGMConfig())
    for p in picks:
        assert p.collision_free[p.selected]
        assert check.is_collision_free(p.grasp.pose[None], np.array([p.grasp.width]), cloud)[0]
    again = HGM(HGMConfig(selection="random", seed=2)).grasp(obj, cloud)
    np.testing.assert_array_equal(again.pose, picks[2].grasp.pose)


# --- failures and configuration -------------------------------------------------------------------------------
def test_failures_name_their_reason(scenes):
    center, size = CUBE
    cloud = scenes.boxes((center, size, RED))
    far = scenes.box_object("ghost", (0.6, 0.6, 0.02), size)
    with pytest.raises(GraspError, match="no cloud points within"):
        HGM(HGMConfig()).grasp(far, cloud)
    wide = scenes.boxes(((0.0, 0.0, 0.05), (0.12, 0.12, 0.1), RED))
    with pytest.raises(GraspError, match="no antipodal pair"):
        HGM(HGMConfig()).grasp(scenes.box_object("crate", (0.0, 0.0, 0.05), (0.12, 0.12, 0.1)), wide)
    sheet = ((0.0, 0.0, 0.005), (0.06, 0.03, 0.01))  # a 1 cm sheet: every grasp puts the fingers in the table
    with pytest.raises(GraspError, match="candidates on 'sheet' collide"):
        HGM(HGMConfig()).grasp(scenes.box_object("sheet", *sheet), scenes.boxes((*sheet, RED)))
    with pytest.raises(GraspError, match="colour-matched"):
        HGM(HGMConfig()).grasp(scenes.box_object("cube", center, size), cloud,
                               object_colors=np.array([[0, 255, 0]], dtype=np.uint8))


def test_config_is_validated():
    with pytest.raises(ConfigError):
        HGMConfig(selection="best")
    with pytest.raises(ConfigError):
        HGMConfig(approach_cone_deg=0.0)
    with pytest.raises(UnknownNameError, match="antipodal"):
        HGM(HGMConfig(generator="m2t2"))


# --- generator contract ---------------------------------------------------------------------------------------
class TopDownGenerator:
    """A stand-in learned generator: one straight-down grasp at the target centre, closing along x."""

    name = "top_down"

    def generate(self, request: GraspRequest, rng: np.random.Generator) -> GraspCandidates:
        c = request.target.center()
        T = pose(gripper_rotation(request.preferred_approach, 90.0), c)
        return GraspCandidates(T[None], np.array([0.05]), c[None], np.ones(1))


def test_a_registered_generator_drops_in(scenes):
    assert "antipodal" in GRASP_GENERATORS.names()
    if "top_down_test" not in GRASP_GENERATORS:
        GRASP_GENERATORS.add("top_down_test", TopDownGenerator)
    center, size = CUBE
    cloud = scenes.boxes((center, size, RED))
    g = HGM(HGMConfig(generator="top_down_test")).grasp(scenes.box_object("cube", center, size), cloud)
    assert g.n_candidates == 1 and g.n_collision_free == 1
    np.testing.assert_allclose(np.abs(g.pose[:3, 0]), [1.0, 0.0, 0.0], atol=1e-9)
