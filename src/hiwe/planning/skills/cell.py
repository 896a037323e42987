"""Rules skills for the paper's real-cell tasks: ``cell_put`` (move_spray_bottle: "move the spray bottle onto the
plate"), ``cell_drawer`` (open_drawer) and ``cell_sort`` (sort_object); open_jar is :mod:`hiwe.planning.skills.jar`.

They read only the scene description (named 3D points in the robot base frame, metres) and the instruction, like
every rules skill, and use the planner's heights (``pregrasp_height``, ``lift_z``, ``retreat_height``: set them for
the arm; ``hiwe real`` defaults to the Piper's, whose TCP points straight down only below z ~0.11 m).
"""

from __future__ import annotations

import re

import numpy as np

from hiwe.errors import PlanningError
from hiwe.geometry.top_down import top_down_yaw_closing
from hiwe.planning.instruction import NOUNS, PUT_VERBS, name_words, parse_instruction
from hiwe.planning.protocol import move_line
from hiwe.planning.rules import RulesPlanner
from hiwe.planning.skills._tabletop import words
from hiwe.types import SceneDescription, SceneObject


def _mentioned(instruction: str, scene: SceneDescription) -> list[SceneObject]:
    """Scene objects whose whole name appears in the instruction, in the order they are mentioned (a name inside
    a longer mentioned name, "drawer" in "drawer handle", counts once, as the longer one)."""
    text = " ".join(words(instruction))
    spans = []
    for o in scene.objects:
        m = re.search(rf"\b{re.escape(' '.join(name_words(o.name)))}\b", text)
        if m and name_words(o.name):
            spans.append((m.start(), -len(m.group()), m.end(), o))
    out, taken = [], []
    for s, _, e, o in sorted(spans, key=lambda x: (x[0], x[1])):
        if not any(s >= a and e <= b for a, b in taken):
            out.append(o)
            taken.append((s, e))
    return out


class PutNamedSkill:
    """Pick an object the built-in put has no noun for (a spray bottle) and place it on or in another named one."""

    @staticmethod
    def _pair(instruction: str, scene: SceneDescription) -> tuple[SceneObject, SceneObject] | None:
        if not set(words(instruction)) & PUT_VERBS:
            return None
        try:
            parse_instruction(instruction)
            return None  # the built-in put (blocks, cups, targets) handles it
        except PlanningError:
            pass
        found = _mentioned(instruction, scene)
        if len(found) != 2 or any(NOUNS.get(w) for w in name_words(found[0].name)):
            return None
        return found[0], found[1]

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """True for a put of two named objects that no other rules skill takes (it is the most general one, so it
        yields to every task-family skill whatever their names' order)."""
        if self._pair(instruction, scene) is None:
            return False
        from hiwe.planning.rules import RULE_SKILLS

        return not any(RULE_SKILLS.get(n).matches(instruction, scene) for n in RULE_SKILLS.names() if n != "cell_put")

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        pair = self._pair(scene.instruction, scene)
        if pair is None:
            raise PlanningError("rules planner: the instruction does not name an object and where to put it")
        obj, target = pair
        planner._check_inside(obj, scene)
        planner._check_inside(target, scene)
        return [f"# put {obj.name!r} on {target.name!r}"] + planner._pick_and_place(obj, target, scene)


class OpenDrawerSkill:
    """Grasp the drawer's handle from above and pull it straight out along the drawer's axis.

    The axis is horizontal and perpendicular to the handle's long side (the handle's points' principal direction),
    pointing away from the drawer's own points (else toward the robot); the pull is ``pull`` metres, linear. No
    ``grasp=``: the pinch is planned across the handle's bar for the pull along the drawer's axis, and HGM's box
    model (the fingers swept fully open) leaves no room between a handle and the drawer's front, which the open
    fingers straddle with a few millimetres to spare.
    """

    VERBS = frozenset({"open", "pull"})

    def __init__(self, pull: float = 0.10) -> None:
        self.pull = pull

    @staticmethod
    def _parts(scene: SceneDescription) -> tuple[SceneObject | None, SceneObject | None]:
        handles = [o for o in scene.objects if {"drawer", "handle"} <= set(name_words(o.name))]
        bodies = [o for o in scene.objects if "drawer" in name_words(o.name) and "handle" not in name_words(o.name)]
        return (handles[0] if len(handles) == 1 else None), (bodies[0] if len(bodies) == 1 else None)

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = set(words(instruction))
        return bool(w & self.VERBS) and "drawer" in w and self._parts(scene)[0] is not None

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        handle, body = self._parts(scene)
        if handle is None:
            raise PlanningError("rules planner: the scene has no drawer handle; objects: "
                                + (", ".join(repr(o.name) for o in scene.objects) or "none"))
        planner._check_inside(handle, scene)
        pts = np.asarray(handle.points, dtype=float).reshape(-1, 3)
        xy = np.asarray(handle.center, dtype=float)[:2]
        centred = pts[:, :2] - pts[:, :2].mean(axis=0)
        long_side = np.linalg.svd(centred, full_matrices=False)[2][0] if len(pts) >= 2 else np.array([0.0, 1.0])
        out = np.array([-long_side[1], long_side[0]])
        away = xy - (np.asarray(body.center, dtype=float)[:2] if body is not None else np.zeros(2))
        if body is None:
            away = -away  # toward the robot base
        out = out if out @ away >= 0 else -out
        z = max(float(pts[:, 2].max()) - 0.006, planner.min_grasp_z)
        yaw = top_down_yaw_closing(out)
        end = xy + out * self.pull
        return [
            f"# pull {self.pull:.2f} m along ({out[0]:.2f}, {out[1]:.2f}), across the handle's long side",
            "open",
            move_line(np.r_[xy, z + planner.pregrasp_height], approach="down", yaw=yaw, note="above the handle"),
            move_line(np.r_[xy, z], approach="down", yaw=yaw, linear=True, note="fingers around the handle"),
            "close",
            move_line(np.r_[end, z], linear=True, note="pull the drawer out"),
            "open",
            move_line(np.r_[end, z + planner.retreat_height], linear=True, note="let go, retreat upwards"),
        ]


class SortSkill:
    """"sort ... into the bins": each ``<colour> bin`` gets the other scene object of the same colour word, picked
    and placed into it in turn (the bins in name order)."""

    @staticmethod
    def _pairs(scene: SceneDescription) -> list[tuple[SceneObject, SceneObject]]:
        pairs = []
        for b in sorted(scene.objects, key=lambda o: o.name):
            nw = name_words(b.name)
            if "bin" not in nw or len(nw) < 2:
                continue
            same = [o for o in scene.objects if o is not b and "bin" not in name_words(o.name)
                    and name_words(o.name)[0] == nw[0]]
            if len(same) == 1:
                pairs.append((same[0], b))
        return pairs

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        w = set(words(instruction))
        return "sort" in w and bool(w & {"bin", "bins"}) and bool(self._pairs(scene))

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        pairs = self._pairs(scene)
        if not pairs:
            raise PlanningError("rules planner: no object of a bin's colour in the scene")
        out = []
        for obj, b in pairs:
            planner._check_inside(obj, scene)
            planner._check_inside(b, scene)
            out += [f"# {obj.name!r} into {b.name!r}"] + planner._pick_and_place(obj, b, scene)
        return out


PUT_NAMED = PutNamedSkill()
OPEN_DRAWER = OpenDrawerSkill()
SORT = SortSkill()
