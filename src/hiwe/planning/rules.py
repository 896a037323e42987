"""Planner ``rules``: a scripted, non-LLM baseline.

It reads only the :class:`hiwe.types.SceneDescription` (object names, 3D points, centres, extents, obstacle points,
workspace) and the instruction, writes its plan as protocol *text* (with comments saying why) and parses that text
with :func:`hiwe.planning.protocol.parse_plan`, so it is an exact drop-in for a language-model planner. It never
sees the simulator.

Skills (the instruction picks one; see :func:`hiwe.planning.instruction.parse_instruction`):

- **pick-and-lift** ("pick up the red block and lift it up to the target", "grasp the red block to the target",
  "lift the red block up to the target", "pick up the red cup"): open, go 0.10 m above the object's top, descend
  (linear) to the grasp point with ``grasp=``, close, lift straight up to z = 0.15 m.
- **put** ("slide the block to target", "push the block until it is sitting on top of the target", "put the red
  block on the target", ...): with ``put_skill="auto"`` (the default) an instruction that says push or slide
  (:data:`hiwe.planning.instruction.PUSH_VERBS`; every Put_block / Push_block instruction does) is pushed, any
  other is picked and placed; ``"push"`` / ``"pick_and_place"`` force one.
  *Push*: closed fingers side by side, leaning ``push_tilt_deg`` (45) into the push so that the hand trails behind
  the fingertips (a vertical hand blocks its wrist on pushes near the robot), lowered ``push_standoff`` behind the
  block's back face at half its height, then one straight line until the block's centre is over the target's.
  *Pick and place*: grasp as below, lift, carry above the target's centre (high enough to clear obstacle points on
  the way), lower until the block's bottom is 0.01 m above the target's top surface, open, retreat 0.10 m up.

Geometry (world frame = robot base frame, metres; z up, table top z = 0):

- grasp height = the top of the object's points minus half a typical graspable height (0.05 m), at least 0.015 m
  above the table; objects are assumed to rest on the table (the visible points rarely reach an object's bottom),
  so the carried block's bottom is ``grasp_z`` below the TCP;
- grasp xy = the object's bounding-box centre (a cup is grasped on its rim, on the side facing the robot);
- yaw of a top-down grasp: :func:`hiwe.geometry.top_down.top_down_yaw`, the finger-closing direction along which
  the points' horizontal extent is smallest, so that the fingers close across the object's narrower side (HGM
  refines the grasp anyway).

Every waypoint comes from the scene, never from numbers in the instruction, and must lie inside the workspace:
nothing is clamped; a target outside raises :class:`hiwe.errors.OutOfWorkspaceError`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from hiwe.config import with_options
from hiwe.errors import ConfigError, OutOfWorkspaceError, PlanningError
from hiwe.geometry.top_down import top_down_yaw, top_down_yaw_closing
from hiwe.planning.base import Planner, register_planner
from hiwe.planning.config import RulesPlannerConfig
from hiwe.planning.instruction import NOUNS, name_words, parse_instruction, resolve_object
from hiwe.planning.protocol import MAX_WAYPOINTS, move_line, parse_plan
from hiwe.registry import Registry
from hiwe.types import Plan, SceneDescription, SceneObject


@dataclass(frozen=True)
class _Grasp:
    xy: np.ndarray
    z: float
    yaw: float
    top: float
    note: str


def _move(
    xy: np.ndarray,
    z: float,
    *,
    yaw: float | None = None,
    linear: bool = False,
    grasp: str | None = None,
    note: str = "",
) -> str:
    """A ``move`` line to (xy, z) to the millimetre; a yaw makes it top-down (``approach=down``), written without
    a sign on a yaw that rounds to zero; no yaw keeps the orientation."""
    if yaw is not None and f"{float(yaw):.1f}" == "-0.0":
        yaw = 0.0
    approach = None if yaw is None else "down"
    return move_line((xy[0], xy[1], z), approach=approach, yaw=yaw, linear=linear, grasp=grasp, note=note, decimals=3)


class RuleSkill(Protocol):
    """A scripted skill of the ``rules`` planner (reads the scene description only, writes protocol lines).

    Register an instance under a name: ``RULE_SKILLS.add("open_box", "hiwe.planning.skills.boxes:OPEN_BOX")``.
    """

    def matches(self, instruction: str, scene: SceneDescription) -> bool:
        """True when this skill handles ``instruction`` in ``scene``."""
        ...

    def lines(self, planner: RulesPlanner, scene: SceneDescription) -> list[str]:
        """Plan lines in the text protocol (``move ...``, ``open``, ``close``); raise PlanningError if impossible."""
        ...


#: Extra skills of the rules planner (lazy "module:attribute" entries, the project's one registry mechanism).
RULE_SKILLS = Registry("rules skill")
RULE_SKILLS.add("close_box", "hiwe.planning.skills.boxes:CLOSE_BOX")
RULE_SKILLS.add("open_box", "hiwe.planning.skills.boxes:OPEN_BOX")
RULE_SKILLS.add("open_jar", "hiwe.planning.skills.jar:OPEN_JAR")
RULE_SKILLS.add("open_wine", "hiwe.planning.skills.wine:OPEN_WINE")
RULE_SKILLS.add("lamp_on", "hiwe.planning.skills.lamp:LAMP_ON")
RULE_SKILLS.add("jenga_pull", "hiwe.planning.skills.jenga:JENGA_PULL")
RULE_SKILLS.add("jenga_insert", "hiwe.planning.skills.jenga:JENGA_INSERT")
RULE_SKILLS.add("umbrella", "hiwe.planning.skills.umbrella:TAKE_UMBRELLA")
RULE_SKILLS.add("knife", "hiwe.planning.skills.knife:PUT_KNIFE")
RULE_SKILLS.add("mustard", "hiwe.planning.skills.mustard:SORT_MUSTARD")
RULE_SKILLS.add("cup", "hiwe.planning.skills.cup:PICKUP_CUP")
RULE_SKILLS.add("bin_place", "hiwe.planning.skills.bin_place:BIN_PLACE")
RULE_SKILLS.add("stack", "hiwe.planning.skills.stack:STACK")
RULE_SKILLS.add("cell_put", "hiwe.planning.skills.cell:PUT_NAMED")
RULE_SKILLS.add("cell_drawer", "hiwe.planning.skills.cell:OPEN_DRAWER")
RULE_SKILLS.add("cell_sort", "hiwe.planning.skills.cell:SORT")


@register_planner("rules")
class RulesPlanner(Planner):
    """Scripted, non-LLM baseline planner (see the module docstring for its skills and geometry).

    Args:
        config: the options (:class:`hiwe.planning.config.RulesPlannerConfig`, metres unless stated):
            ``pregrasp_height`` above the object's top; ``lift_z``, the absolute TCP height after lifting (the
            minimum carry height of put; 0.15 m: a top-down Panda cannot hold its TCP above ~0.2 m closer than
            ~0.22 m to its base); ``typical_height``, the grasp is half of it below the object's top;
            ``min_grasp_z``; ``place_clearance`` between the carried block's bottom and the target's top when
            opening; ``retreat_height`` after placing or pushing; ``obstacle_clearance`` between a carried
            object's bottom and the obstacle points under its path; ``corridor``, the half-width of the strip
            around the carry path in which obstacle points count; ``put_skill`` (``auto``, ``pick_and_place`` or
            ``push``); ``push_standoff`` between the fingers and the block's back face before a push; ``push_tilt_deg``
            how far the fingers lean into a push.
        **options: fields of the config to change (``RulesPlanner(put_skill="push")``).
    """

    #: the open_wine and jenga skills correct the pointed points for where the camera saw them from (its pose and
    #: focal length), when the scene is an :class:`~hiwe.types.ImageScene`.
    reads_image = True

    @classmethod
    def from_config(cls, config: object | None) -> Planner:
        """Construct from the ``rules`` section of the planner config."""
        return cls(config)  # type: ignore[arg-type]

    def __init__(self, config: RulesPlannerConfig | None = None, **options: Any) -> None:
        config = with_options(config or RulesPlannerConfig(), options, what="rules planner")
        if config.put_skill not in ("auto", "pick_and_place", "push"):
            raise ConfigError(f"rules planner: put_skill must be 'auto', 'pick_and_place' or 'push', got "
                              f"{config.put_skill!r}")
        values = {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.name != "put_skill"}
        bad = {k: v for k, v in values.items() if not (np.isfinite(v) and v >= 0)}
        if bad:
            raise ConfigError(f"rules planner: options must be finite and >= 0 (metres), got {bad}")
        self.config = config
        for name, value in values.items():  # the skills read them as attributes (pregrasp_height, lift_z, ...)
            setattr(self, name, float(value))
        self.put_skill = config.put_skill

    # -- the contract --------------------------------------------------------------------------------------------

    def plan(self, scene: SceneDescription, *, rng: np.random.Generator | None = None) -> Plan:
        """Plan for ``scene.instruction`` (deterministic: ``rng`` is ignored).

        Raises:
            PlanningError: unknown instruction, or a named object missing / ambiguous in the scene.
            OutOfWorkspaceError: an object (or a waypoint derived from it) lies outside the workspace.
        """
        text = self.plan_text(scene)
        return parse_plan(
            text, scene.workspace, max_waypoints=MAX_WAYPOINTS, object_names=[o.name for o in scene.objects]
        )

    def plan_text(self, scene: SceneDescription) -> str:
        """The plan in the text protocol, before parsing (what an LLM would answer).

        Skills registered in :data:`RULE_SKILLS` are asked first, in name order (the first whose ``matches``
        accepts the instruction writes the plan); then the built-in pick-and-lift / put skills.
        """
        for name in RULE_SKILLS.names():
            skill = RULE_SKILLS.get(name)
            if skill.matches(scene.instruction, scene):
                lines = skill.lines(self, scene)
                return "\n".join([f"# rules planner: skill {name}"] + lines) + "\n"
        intent = parse_instruction(scene.instruction)
        obj = resolve_object(intent.obj, scene)
        self._check_inside(obj, scene)
        head = [f"# rules planner: skill {intent.skill}; object {obj.name!r}"]
        if intent.skill == "pick_and_lift":
            return "\n".join(head + self._pick_and_lift(obj)) + "\n"
        assert intent.target is not None
        target = resolve_object(intent.target, scene)
        self._check_inside(target, scene)
        skill = self.put_skill if self.put_skill != "auto" else "push" if intent.pushing else "pick_and_place"
        head[0] += f"; target {target.name!r}; {skill}"
        body = self._push(obj, target) if skill == "push" else self._pick_and_place(obj, target, scene)
        return "\n".join(head + body) + "\n"

    # -- geometry ------------------------------------------------------------------------------------------------

    @staticmethod
    def _check_inside(obj: SceneObject, scene: SceneDescription) -> None:
        ws = scene.workspace
        c = np.asarray(obj.center, dtype=float)
        k = ws.outside_axis(c, tol=0.0)
        if k is not None:
            axis = "xyz"[k]
            raise OutOfWorkspaceError(
                f"rules planner: {obj.name!r} (centre {axis} = {c[k]:.3f} m) lies outside the workspace, whose "
                f"{axis} range is [{ws.low[k]:.3f}, {ws.high[k]:.3f}] m; it cannot be reached"
            )

    def _grasp(self, obj: SceneObject) -> _Grasp:
        pts = np.asarray(obj.points, dtype=float).reshape(-1, 3)
        top = float(pts[:, 2].max())
        centre = np.asarray(obj.center, dtype=float)[:2]
        if any(NOUNS.get(w) == "cup" for w in name_words(obj.name)):
            # a cup is wider than the open fingers: pinch its rim on the side facing the robot base
            radius = float(max(np.asarray(obj.extent, dtype=float)[:2])) / 2
            toward_base = -centre / np.linalg.norm(centre) if np.linalg.norm(centre) > 1e-6 else np.array([-1.0, 0.0])
            xy = centre + toward_base * max(radius - 0.01, 0.0)
            z = max(top - 0.02, self.min_grasp_z)
            return _Grasp(xy, z, top_down_yaw_closing(toward_base), top, "rim grasp, fingers close radially")
        yaw, width = top_down_yaw(pts)
        z = max(top - self.typical_height / 2, self.min_grasp_z)
        return _Grasp(centre, z, yaw, top, f"fingers close across the narrow side ({width:.3f} m)")

    def _pick(self, obj: SceneObject, g: _Grasp, lift_to: float) -> list[str]:
        return [
            "open",
            _move(
                g.xy,
                g.top + self.pregrasp_height,
                yaw=g.yaw,
                note=f"pre-grasp {self.pregrasp_height:.2f} m above the top (z {g.top:.3f})",
            ),
            _move(g.xy, g.z, yaw=g.yaw, linear=True, grasp=obj.name, note=g.note),
            "close",
            _move(g.xy, lift_to, linear=True, note="lift straight up"),
        ]

    def _pick_and_lift(self, obj: SceneObject) -> list[str]:
        return self._pick(obj, self._grasp(obj), self.lift_z)

    def _carry_height(self, a: np.ndarray, b: np.ndarray, below_tcp: float, scene: SceneDescription) -> float:
        """TCP height that keeps a carried object ``below_tcp`` deep clear of obstacle points near segment a-b."""
        obs = np.asarray(scene.obstacles, dtype=float).reshape(-1, 3)
        need = self.lift_z
        if len(obs):
            ab = b - a
            t = np.clip(((obs[:, :2] - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
            d = np.linalg.norm(obs[:, :2] - (a + t[:, None] * ab), axis=1)
            near = obs[d <= self.corridor]
            if len(near):
                need = max(need, float(near[:, 2].max()) + self.obstacle_clearance + below_tcp)
        if need > scene.workspace.high[2]:
            raise PlanningError(
                f"rules planner: carrying over the obstacles needs the TCP at z = {need:.3f} m, above the workspace's "
                f"z <= {scene.workspace.high[2]:.3f} m"
            )
        return need

    def _pick_and_place(self, obj: SceneObject, target: SceneObject, scene: SceneDescription) -> list[str]:
        g = self._grasp(obj)
        below_tcp = g.z  # the object rests on the table: its bottom is g.z below the TCP
        txy = np.asarray(target.center, dtype=float)[:2]
        surface = float(np.asarray(target.points, dtype=float)[:, 2].max())
        place_z = surface + self.place_clearance + below_tcp
        carry = max(self._carry_height(g.xy, txy, below_tcp, scene), place_z)
        return self._pick(obj, g, carry) + [
            # no orientation: the gripper keeps the grasp's (HGM may have refined it), so the block is not twisted
            _move(txy, carry, note=f"above the target's centre, carry height {carry:.3f}"),
            _move(
                txy,
                place_z,
                linear=True,
                note=f"bottom {self.place_clearance:.3f} m above the target surface (z {surface:.3f})",
            ),
            "open",
            _move(txy, place_z + self.retreat_height, linear=True, note="retreat upwards"),
        ]

    def _push(self, obj: SceneObject, target: SceneObject) -> list[str]:
        pts = np.asarray(obj.points, dtype=float).reshape(-1, 3)
        bxy = np.asarray(obj.center, dtype=float)[:2]
        txy = np.asarray(target.center, dtype=float)[:2]
        d = txy - bxy
        dist = float(np.linalg.norm(d))
        if dist < 0.005:
            raise PlanningError(
                f"rules planner: {obj.name!r} is already on {target.name!r} (centres {dist:.3f} m apart)"
            )
        u = d / dist
        proj = (pts[:, :2] - bxy) @ u
        back = float(-proj.min())  # centre to the back face, along the push
        top = float(pts[:, 2].max())
        z = max(top / 2, self.min_grasp_z)
        start = bxy - u * (back + self.push_standoff)
        end = txy - u * (back + 0.01)  # the fingers' front (~1 cm ahead of the TCP) leaves the block centred
        closing = np.array([-u[1], u[0], 0.0])  # fingers side by side, facing the push
        tilt = np.deg2rad(self.push_tilt_deg)  # fingers lean into the push: the hand trails behind the fingertips
        approach = np.array([u[0] * np.sin(tilt), u[1] * np.sin(tilt), -np.cos(tilt)])

        def line(xy: np.ndarray, zz: float, note: str, orient: bool = False, linear: bool = True) -> str:
            return move_line((xy[0], xy[1], zz), approach=approach if orient else None,
                             closing=closing if orient else None, linear=linear, note=note, decimals=3)

        return [
            "close",
            line(start, top + self.pregrasp_height / 2, "above the start of the push, behind the block", orient=True,
                 linear=False),
            line(start, z, "down behind the block, at half its height"),
            line(end, z, "push the block onto the target's centre"),
            line(end, top + self.retreat_height, "retreat upwards"),
        ]
