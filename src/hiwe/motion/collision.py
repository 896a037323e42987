"""Collision checking of arm configurations against a snapshot of the world.

A :class:`CollisionChecker` copies the world's model and its current state (the qpos of every joint: arm,
fingers, free objects) when it is made; later changes to the live simulation do not reach it, so make a new
checker after the scene has changed (e.g. after every executed motion). :meth:`CollisionChecker.is_valid` sets
the 7 arm joints, runs ``mj_kinematics`` + ``mj_collision`` (the collision part of ``mj_fwdPosition``, no
dynamics) on a private :class:`mujoco.MjData`, and filters the contacts.

Invalid is: a joint outside its limits; a contact between a robot geom (or a held object) and any other geom
deeper than the tolerance; a contact between two robot geoms (MuJoCo already skips parent-child pairs and the
model's finger excludes, so what is left is self-collision of non-adjacent links).

In the private model, geoms that can never matter do not collide at all (object-object and object-table pairs;
ignored entities), which keeps a check at a few tens of microseconds.
"""

from __future__ import annotations

import copy
from collections.abc import Iterable

import mujoco
import numpy as np

from hiwe.sim.world import World

#: A held object closer than this to an environment geom when the checker is made touches it (metres).
HELD_TOUCH = 5e-4
#: contype / conaffinity bits of the private model: robot-like geoms collide with each other through the model's
#: own bit 0, environment geoms only with robot-like ones through bit 1.
_ENV_BIT = 2


def _entity_ids(world: World, entities: Iterable[str | int]) -> set[int]:
    ids: set[int] = set()
    for e in entities:
        if isinstance(e, str):
            if e not in world.entity_ids:
                raise KeyError(f"unknown entity {e!r}; known: {sorted(world.entity_ids)}")
            ids.add(world.entity_ids[e])
        else:
            ids.add(int(e))
    return ids


class CollisionChecker:
    """Validity of arm configurations in a frozen copy of the world.

    Args:
        world: the world; its model is copied and its current qpos snapshotted (fingers and objects stay there).
            Its ``robot`` (:class:`hiwe.sim.robot.RobotSpec`) names the finger and hand bodies.
        ignore_entities: entity names (``"red block"``) or ids whose geoms are ignored entirely (e.g. the object
            about to be grasped, for the last centimetres of an approach). The robot (1) cannot be ignored.
        allow_initial_contacts: contacts of robot (or held-object) geoms that exist in the snapshot are allowed
            as long as they get no deeper than ``initial_slack`` beyond their snapshot depth (a held object
            between the fingers, a fingertip resting on the table after a push). A held object's near-contacts
            (closer than :data:`HELD_TOUCH`: a grasped brick resting on the layer below) count as contacts at
            depth 0, so that it may slide along what it rests on.
        margin: penetration tolerance, metres: a contact is a collision when its signed distance is below
            ``-margin``. Negative values demand clearance (e.g. -0.01 keeps robot geoms 1 cm from everything
            but themselves; self-contacts are never tolerated beyond ``max(margin, 0)``).
        ignore_movable: ignore every task body that can move: under a free joint, or under a hinge / slide /
            ball joint of an articulated task object (a box lid, a lamp button), except held objects: for linear
            contact moves such as pushing, pressing, swinging a lid, or a grasp approach's last centimetres.
        attach: held objects that move with the hand. ``"auto"``: when the gripper is closed, every free body
            touching both fingers in the snapshot. Otherwise entity names/ids (``()`` for none). A held object
            keeps its snapshot pose relative to the hand and is checked against everything like a robot link.
        initial_slack: extra depth, metres, that an initial contact may gain.
        limit_tol: tolerance of the joint-limit test, radians (a settled arm can rest a hair beyond a limit).

    Attributes:
        model, data: the private model copy and data.
        q_snapshot: (7,) arm configuration of the snapshot, radians.
        attached_entities: entity ids treated as held.
        n_checks: number of :meth:`is_valid` calls so far.
    """

    def __init__(
        self,
        world: World,
        *,
        ignore_entities: Iterable[str | int] = frozenset(),
        allow_initial_contacts: bool = True,
        margin: float = 0.0,
        ignore_movable: bool = False,
        attach: str | Iterable[str | int] = "auto",
        initial_slack: float = 0.01,
        limit_tol: float = 1e-3,
    ) -> None:
        self.world = world
        self.margin = float(margin)
        self.initial_slack = float(initial_slack)
        m = copy.deepcopy(world.model)
        self.model = m
        self.data = mujoco.MjData(m)
        self.data.qpos[:] = world.data.qpos
        # Static task objects are mocap bodies placed per episode: their poses live in data, not in qpos.
        self.data.mocap_pos[:] = world.data.mocap_pos
        self.data.mocap_quat[:] = world.data.mocap_quat
        self.data.qvel[:] = 0.0
        self._arm = np.asarray(world.arm_qpos)
        self._lo = world.joint_limits[:, 0] - limit_tol
        self._hi = world.joint_limits[:, 1] + limit_tol
        self.q_snapshot = self.data.qpos[self._arm].copy()
        self.n_checks = 0

        geom_entity = np.asarray(world.geom_entity)
        ignored = _entity_ids(world, ignore_entities) - {1}
        self.ignored_entities = frozenset(ignored)
        movable_body = self._movable_bodies(m)
        articulated_body = self._movable_bodies(m, any_joint=True)
        collides = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        self._free_roots = self._free_root_bodies(m)

        # Held objects.
        mujoco.mj_kinematics(m, self.data)
        if attach == "auto":
            attached = self._detect_held(world, geom_entity, movable_body) if not world.gripper_open else set()
        else:
            attached = _entity_ids(world, attach)
        attached -= {0, 1}
        self.attached_entities = frozenset(attached)
        self._hand_body = m.body(world.robot.hand_body).id
        self._attached: list[tuple[int, np.ndarray, np.ndarray]] = []  # (qpos address, T_hand_obj, quat buffer)
        roots = {self._root_of(m, b) for e in attached for b in world.entity_bodies(world.id_to_name[e])}
        for root in sorted(roots):
            jnt = self._free_roots.get(root)
            if jnt is None:
                raise ValueError(f"held entity body {m.body(root).name!r} has no free joint to move it by")
            T_hand = self._body_T(self.data, self._hand_body)
            T_obj = self._body_T(self.data, root)
            self._attached.append((int(m.jnt_qposadr[jnt]), np.linalg.inv(T_hand) @ T_obj, np.zeros(4)))

        # Geom classes and the private collision filter.
        is_robot = geom_entity == 1
        is_attached = np.isin(geom_entity, list(attached)) if attached else np.zeros(m.ngeom, dtype=bool)
        drop = np.isin(geom_entity, list(ignored)) if ignored else np.zeros(m.ngeom, dtype=bool)
        if ignore_movable:
            drop |= articulated_body[m.geom_bodyid] & ~is_attached & ~is_robot
        self._robotlike = is_robot | is_attached
        for g in range(m.ngeom):
            if not collides[g] or drop[g]:
                m.geom_contype[g] = 0
                m.geom_conaffinity[g] = 0
            elif is_attached[g]:
                m.geom_contype[g] = 1
                m.geom_conaffinity[g] = 1 | _ENV_BIT
            elif is_robot[g]:
                m.geom_conaffinity[g] |= _ENV_BIT
            else:
                m.geom_contype[g] = _ENV_BIT
                m.geom_conaffinity[g] = 0
        if self.margin < 0:
            rl = self._robotlike
            m.geom_margin[rl] = np.maximum(m.geom_margin[rl], -self.margin)
        self._env_thr = -self.margin
        self._self_thr = -max(self.margin, 0.0)

        # Initial contacts.
        self._allowed: dict[tuple[int, int], float] = {}
        if allow_initial_contacts:
            self._place_attached()
            mujoco.mj_collision(m, self.data)
            for g1, g2, dist in self._bad_contacts():
                key = (min(g1, g2), max(g1, g2))
                self._allowed[key] = min(self._allowed.get(key, np.inf), dist)
            if attached:
                self._allow_held_touches(is_attached)

    def _allow_held_touches(self, is_attached: np.ndarray) -> None:
        """Count a held object's near-contacts (within :data:`HELD_TOUCH` of the environment) as initial contacts
        at depth 0: a grasped brick resting on the layer below, or against its neighbour, may slide along them
        (up to ``initial_slack`` deep), as it may along surfaces it already penetrates."""
        m, d = self.model, self.data
        saved = m.geom_margin.copy()
        m.geom_margin[is_attached] = np.maximum(m.geom_margin[is_attached], HELD_TOUCH)
        try:
            mujoco.mj_collision(m, d)
            for i in range(d.ncon):
                g1, g2 = int(d.contact.geom[i, 0]), int(d.contact.geom[i, 1])
                if is_attached[g1] == is_attached[g2] or self._robotlike[g1] and self._robotlike[g2]:
                    continue
                if d.contact.dist[i] < HELD_TOUCH:
                    key = (min(g1, g2), max(g1, g2))
                    self._allowed[key] = min(self._allowed.get(key, np.inf), float(d.contact.dist[i]), 0.0)
        finally:
            m.geom_margin[:] = saved

    # --- setup helpers ---------------------------------------------------------------------------------------
    @staticmethod
    def _free_root_bodies(m: mujoco.MjModel) -> dict[int, int]:
        return {int(m.jnt_bodyid[j]): j for j in range(m.njnt) if m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE}

    @staticmethod
    def _movable_bodies(m: mujoco.MjModel, any_joint: bool = False) -> np.ndarray:
        """(nbody,) True for bodies under (or at) a free joint (``any_joint``: under any joint at all)."""
        mov = np.zeros(m.nbody, dtype=bool)
        for j in range(m.njnt):
            if any_joint or m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                mov[m.jnt_bodyid[j]] = True
        for b in range(1, m.nbody):  # parents come before children
            mov[b] |= mov[m.body_parentid[b]]
        return mov

    def _root_of(self, m: mujoco.MjModel, b: int) -> int:
        """The nearest body at or above ``b`` that has a free joint (or ``b`` when none)."""
        c = b
        while c > 0:
            if c in self._free_roots:
                return c
            c = int(m.body_parentid[c])
        return b

    @staticmethod
    def _body_T(d: mujoco.MjData, b: int) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = d.xmat[b].reshape(3, 3)
        T[:3, 3] = d.xpos[b]
        return T

    def _detect_held(self, world: World, geom_entity: np.ndarray, movable_body: np.ndarray) -> set[int]:
        m, d = self.model, self.data
        mujoco.mj_collision(m, d)
        left = {m.body(n).id for n in world.robot.left_finger}
        right = {m.body(n).id for n in world.robot.right_finger}
        touch: dict[int, set[str]] = {}
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom1[i]), int(d.contact.geom2[i])
            if d.contact.dist[i] > 1e-3:
                continue
            for ga, gb in ((g1, g2), (g2, g1)):
                b = int(m.geom_bodyid[ga])
                side = "l" if b in left else "r" if b in right else None
                if side and geom_entity[gb] >= 2 and movable_body[m.geom_bodyid[gb]]:
                    touch.setdefault(int(geom_entity[gb]), set()).add(side)
        return {e for e, sides in touch.items() if sides == {"l", "r"}}

    # --- checking --------------------------------------------------------------------------------------------
    def _place_attached(self) -> None:
        if not self._attached:
            return
        d = self.data
        T_hand = self._body_T(d, self._hand_body)
        for adr, T_rel, quat in self._attached:
            T = T_hand @ T_rel
            d.qpos[adr:adr + 3] = T[:3, 3]
            mujoco.mju_mat2Quat(quat, T[:3, :3].ravel())
            d.qpos[adr + 3:adr + 7] = quat
        mujoco.mj_kinematics(self.model, d)

    def _bad_contacts(self) -> list[tuple[int, int, float]]:
        """Contacts in ``self.data`` deeper than their threshold, as (geom1, geom2, dist)."""
        d = self.data
        if d.ncon == 0:
            return []
        geom = d.contact.geom
        dist = d.contact.dist
        both = self._robotlike[geom].all(axis=1)
        bad = np.flatnonzero(dist < np.where(both, self._self_thr, self._env_thr))
        return [(int(geom[i, 0]), int(geom[i, 1]), float(dist[i])) for i in bad]

    def is_valid(self, q: np.ndarray) -> bool:
        """True when the arm configuration ``q`` ((7,) radians) is within limits and collision-free."""
        self.n_checks += 1
        q = np.asarray(q, dtype=float)
        if np.any(q < self._lo) or np.any(q > self._hi):
            return False
        m, d = self.model, self.data
        d.qpos[self._arm] = q
        mujoco.mj_kinematics(m, d)
        if self._attached:
            self._place_attached()
        mujoco.mj_collision(m, d)
        if d.ncon == 0:
            return True
        allowed = self._allowed
        for g1, g2, dist in self._bad_contacts():
            d0 = allowed.get((g1, g2) if g1 < g2 else (g2, g1))
            if d0 is None or dist < d0 - self.initial_slack:
                return False
        return True

    def is_segment_valid(self, qa: np.ndarray, qb: np.ndarray, resolution: float = 0.02) -> bool:
        """True when every configuration on the straight joint-space segment ``qa`` -> ``qb`` is valid.

        Checked at points no more than ``resolution`` radians apart in every joint (both ends included).
        """
        qa, qb = np.asarray(qa, dtype=float), np.asarray(qb, dtype=float)
        n = max(1, int(np.ceil(np.max(np.abs(qb - qa)) / resolution)))
        return all(self.is_valid(qa + (qb - qa) * (i / n)) for i in range(n + 1))

    def is_path_valid(self, path: np.ndarray, resolution: float = 0.02) -> bool:
        """True when the piecewise-linear joint path ``path`` ((T, 7) radians) is valid at ``resolution``."""
        path = np.asarray(path, dtype=float)
        if len(path) == 1:
            return self.is_valid(path[0])
        return all(self.is_segment_valid(path[i], path[i + 1], resolution) for i in range(len(path) - 1))

    def collisions(self, q: np.ndarray) -> list[tuple[str, str, float]]:
        """Why ``q`` is invalid: (geom/body name, other geom/body name, signed distance m) per offending contact.

        Contacts allowed as initial ones are left out; a joint-limit violation is reported as
        ``("joint<i>", "limit", excess rad)``. Empty when ``q`` is valid.
        """
        q = np.asarray(q, dtype=float)
        out: list[tuple[str, str, float]] = []
        for i in range(7):
            if q[i] < self._lo[i] or q[i] > self._hi[i]:
                excess = max(self._lo[i] - q[i], q[i] - self._hi[i])
                out.append((f"joint{i + 1}", "limit", float(excess)))
        m, d = self.model, self.data
        d.qpos[self._arm] = q
        mujoco.mj_kinematics(m, d)
        self._place_attached()
        mujoco.mj_collision(m, d)
        for g1, g2, dist in self._bad_contacts():
            d0 = self._allowed.get((min(g1, g2), max(g1, g2)))
            if d0 is not None and dist >= d0 - self.initial_slack:
                continue
            out.append((self._name(g1), self._name(g2), dist))
        return out

    def _name(self, g: int) -> str:
        m = self.model
        return m.geom(g).name or m.body(int(m.geom_bodyid[g])).name
