"""Rerun recordings of episodes: every stage's product and the robot's motion on one simulated-time timeline.

One ``.rrd`` file per episode (``rerun-sdk``, the ``viz`` extra; ``hiwe view DIR`` opens it). Timeline
``sim_time``: simulated seconds since the episode's reset (on the real cell: the arm's clock, seconds since the
episode's first command; :func:`hiwe.real.episode.record_real_episode`). Everything the agent computed before
moving (the observation, points, lifted scene, plan, grasps) is logged at the time it was computed, 0 s for the
HiWE pipeline; each planned joint path at the time its execution started; the robot's state at
:attr:`EpisodeRecording.fps` samples per simulated second (the real arm: at each command); the outcome at the end.
World frame = HiWE's world (robot base) frame, metres.

Entities (what the tests read back)::

    world/cameras/<cam>                 Transform3D (camera-to-world) + Pinhole (K, OpenCV axes)
    world/cameras/<cam>/rgb | /depth    Image (H, W, 3) uint8 | DepthImage (H, W) metres (invalid = 0)
    world/cameras/<cam>/points          Points2D: the pointer's points on that camera, labelled by object
    world/scene/objects/<name>          Points3D: the lifted object points (the planner's view), labelled
    world/scene/centers                 Points3D: object centres, labelled
    world/scene/obstacles               Points3D: the obstacle points given to the planner
    world/cloud/fused                   Points3D: the fused RGB-D cloud HGM read (robot excluded), coloured
    world/grasp/<i>/crop | /target      Points3D: HGM's region of interest and the object's segmented cloud
    world/grasp/<i>/kept | /rejected    Points3D (+ Arrows3D approach): candidates passing / failing the collision
                                        filter; /selected: the chosen one; /gripper: LineStrips3D at its pose
    world/plan/planned | /executed      Points3D (labelled steps) + LineStrips3D: the planner's and the executed plan
    world/motion/planned/step_<k>       LineStrips3D: the TCP curve of step k's joint path (forward kinematics)
    world/motion/executed               LineStrips3D: the TCP's executed trajectory (at the end)
    world/robot/tcp                     Points3D: the TCP, every sample (styling: one static row)
    world/robot/links                   Points3D + LineStrips3D: the arm's link origins and the chain, every sample
    robot/joints | robot/gripper        Scalars: the joint positions (7 Panda, 6 Piper; rad) and the finger opening (m)
    log                                 TextLog: the instruction, the pointer's answer, the plan, the outcome
    outcome                             TextDocument: success or the failed stage and reason
"""

from __future__ import annotations

import uuid
from pathlib import Path
from typing import Any

import numpy as np

from hiwe.errors import MissingDependencyError

RRD_FILE = "episode.rrd"
TIMELINE = "sim_time"
_KEPT, _REJECTED, _SELECTED = (60, 200, 90), (220, 60, 60), (40, 120, 255)


def require_rerun() -> Any:
    """The ``rerun`` module.

    Raises:
        MissingDependencyError: rerun-sdk is not installed (``pip install 'hiwe[viz]'``).
    """
    try:
        import rerun as rr
    except ImportError as e:
        raise MissingDependencyError("--viz rerun needs rerun-sdk: pip install 'hiwe[viz]' "
                                     f"(rerun-sdk[numpy1] on numpy 1; {e})") from e
    return rr


def _finite(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return p[np.isfinite(p).all(axis=1)]


def entity_name(name: str) -> str:
    """An object name as one entity-path part (spaces and slashes become underscores)."""
    return name.strip().replace(" ", "_").replace("/", "_") or "_"


def gripper_lines(pose: np.ndarray, width: float, depth: float = 0.05) -> list[np.ndarray]:
    """Line strips drawing a parallel gripper at ``pose`` ((4, 4) TCP pose: x closing, z approach; metres):
    two fingers ``depth`` long ending at the TCP plane, ``width`` apart, a palm and a stem behind it."""
    R, p = pose[:3, :3], pose[:3, 3]
    x, z = R[:, 0] * width / 2, R[:, 2]
    back = p - z * depth
    return [np.stack([p + x, back + x, back - x, p - x]), np.stack([back, back - z * 0.04])]


def blueprint(camera: str = "front") -> Any:
    """The viewer's default layout: the 3D world large on the left; on the right ``camera``'s image with the
    pointer's points, the outcome, the joints over time and the log."""
    import rerun.blueprint as rrb

    side = rrb.Vertical(rrb.Spatial2DView(origin=f"/world/cameras/{camera}", name=f"{camera} camera and points"),
                        rrb.TextDocumentView(origin="/outcome", name="outcome"),
                        rrb.TimeSeriesView(origin="/robot", name="joints (rad), gripper (m)"),
                        rrb.TextLogView(origin="/log", name="instruction, answers, plan"), row_shares=[3, 1, 2, 2])
    world = rrb.Spatial3DView(origin="/world", name="world (robot base frame, m)")
    return rrb.Blueprint(rrb.Horizontal(world, side, column_shares=[3, 2]), collapse_panels=True)


class EpisodeRecording:
    """A Rerun recording of one episode, written to ``path`` as it goes.

    Pass :meth:`on_step` as the agent's ``on_step`` (it is called once after the reset and after every physics
    step; it samples at ``fps``), then :meth:`log_episode` with the result and artefacts, then :meth:`close`.

    Args:
        path: the ``.rrd`` file (its directory is created).
        name: the recording's name (the episode: ``<task>_seed<seed>``).
        fps: robot-state samples per simulated second.
        camera: the camera the viewer's layout shows beside the 3D view (:func:`blueprint`).
    """

    def __init__(self, path: str | Path, name: str, *, fps: float = 20.0, camera: str = "front") -> None:
        rr = require_rerun()
        self.rr, self.path, self.fps = rr, Path(path), float(fps)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.rec = rr.RecordingStream("hiwe", recording_id=f"{name}-{uuid.uuid4().hex[:8]}")
        self.rec.save(str(self.path), default_blueprint=blueprint(camera))
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self.t0: float | None = None
        self._next = 0.0
        self.samples = 0
        self.tcp: list[np.ndarray] = []
        self._buf: dict[str, list] = {"t": [], "links": [], "q": [], "width": []}
        self._world = None
        self.rec.log("world/robot/tcp", rr.Points3D.from_fields(radii=0.006, colors=[(255, 200, 0)]), static=True)
        self.rec.log("world/robot/links", rr.Points3D.from_fields(radii=0.012, colors=[(200, 200, 200)]),
                     rr.LineStrips3D.from_fields(radii=0.006, colors=[(170, 170, 170)]), static=True)

    # --- time -------------------------------------------------------------------------------------------------
    def set_time(self, t: float) -> None:
        """Log what follows at ``t`` seconds on the timeline."""
        self.rec.set_time(TIMELINE, duration=float(t))

    def now(self) -> float:
        """Simulated seconds since the episode's reset (0 before the first step)."""
        return 0.0 if self._world is None or self.t0 is None else float(self._world.data.time - self.t0)

    # --- the robot, sampled -----------------------------------------------------------------------------------
    def on_step(self, world) -> None:
        """The agent's ``on_step``: log the robot's state when a sample is due (always on the first call)."""
        if self.t0 is None:
            self.t0, self._world = float(world.data.time), world
            self._links = self._link_bodies(world)
        t = self.now()
        if t + 1e-9 < self._next:
            return
        self._next = t + 1.0 / self.fps
        self._log_robot(world, t)

    @staticmethod
    def _link_bodies(world) -> tuple[np.ndarray, np.ndarray]:
        """The robot's bodies that carry geometry, base to hand, and each one's parent among them (-1: none)."""
        m = world.model
        bodies = np.unique(m.geom_bodyid[world.robot_geoms])
        parent = np.full(len(bodies), -1)
        index = {int(b): i for i, b in enumerate(bodies)}
        for i, b in enumerate(bodies):
            p = int(m.body_parentid[b])
            while p > 0 and p not in index:
                p = int(m.body_parentid[p])
            parent[i] = index.get(p, -1)
        return bodies, parent

    def _log_robot(self, world, t: float) -> None:
        """Buffer one sample of a simulated robot."""
        self.add_sample(t, world.tcp_pose()[:3, 3], world.data.xpos[self._links[0]] - world.robot.origin_array,
                        world.q, world.finger_width())

    def add_sample(self, t: float, tcp: np.ndarray, links: np.ndarray, q: np.ndarray, width: float) -> None:
        """Buffer one robot sample at ``t`` seconds since the episode's start (sent as columns by
        :meth:`flush_robot`: one call per entity, not one per sample): the TCP (3,), the link origins (L, 3) (the
        chain of :meth:`set_chain`, or of the simulated robot's bodies) in the world frame, metres; the joints (J,)
        radians; the finger opening, metres."""
        self._buf["t"].append(float(t))
        self.tcp.append(np.asarray(tcp, dtype=float).copy())
        self._buf["links"].append(np.asarray(links, dtype=float))
        self._buf["q"].append(np.asarray(q, dtype=float))
        self._buf["width"].append(float(width))
        self.samples += 1

    def set_chain(self, n_links: int) -> None:
        """The robot is a serial chain of ``n_links`` link origins, base first (a robot outside MuJoCo: the real
        arm, whose samples come from :meth:`add_sample`)."""
        self._links = (np.arange(n_links), np.arange(n_links) - 1)

    def flush_robot(self) -> None:
        """Send the buffered robot samples, each at its simulated time (called by :meth:`log_episode` and
        :meth:`close`; a second call sends only what was sampled since)."""
        rr, b = self.rr, self._buf
        n = len(b["t"])
        if n == 0:
            return
        first = len(self.tcp) - n
        idx = [rr.TimeColumn(TIMELINE, duration=np.asarray(b["t"]))]
        links = np.asarray(b["links"])
        _, parent = self._links
        pairs = np.array([(parent[i], i) for i in range(len(parent)) if parent[i] >= 0]).reshape(-1, 2)
        self.rec.send_columns("world/robot/tcp", indexes=idx,
                              columns=rr.Points3D.columns(positions=np.asarray(self.tcp[first:])).partition([1] * n))
        self.rec.send_columns("world/robot/links", indexes=idx, columns=[
            *rr.Points3D.columns(positions=links.reshape(-1, 3)).partition([links.shape[1]] * n),
            *rr.LineStrips3D.columns(strips=list(links[:, pairs].reshape(-1, 2, 3))).partition([len(pairs)] * n)])
        qs = np.asarray(b["q"])
        self.rec.send_columns("robot/joints", indexes=idx,
                              columns=rr.Scalars.columns(scalars=qs.reshape(-1)).partition([qs.shape[1]] * n))
        self.rec.send_columns("robot/gripper", indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(b["width"])))
        self._buf = {k: [] for k in b}

    def log_paths(self, paths: list[dict]) -> None:
        """Log the TCP curve of each planned joint path (``{"step", "t_start", "q"}``: plan step, absolute simulated
        start time in seconds, (T, 7) radians; :func:`hiwe.motion.plan_executor.execute_plan`'s ``paths``) at the time
        its execution started, by forward kinematics on a copy of the world's state."""
        if self._world is None or not paths:
            return
        import mujoco

        w = self._world
        d = mujoco.MjData(w.model)
        d.qpos[:] = w.data.qpos
        for p in paths:
            curve = []
            for qk in np.asarray(p["q"], dtype=float):
                d.qpos[w.arm_qpos] = qk
                mujoco.mj_kinematics(w.model, d)
                R = d.site_xmat[w.tcp_site].reshape(3, 3)
                curve.append(d.site_xpos[w.tcp_site] + w.robot.tcp_offset * R[:, 2] - w.robot.origin_array)
            self.set_time(float(p["t_start"]) - self.t0)
            self.rec.log(f"world/motion/planned/step_{p['step']}",
                         self.rr.LineStrips3D([np.asarray(curve)], radii=0.003, colors=[(120, 180, 255)]))

    # --- the stages' products ---------------------------------------------------------------------------------
    def log_episode(self, result, art, *, t_stages: float = 0.0) -> None:
        """Log what each stage produced (``art``: :class:`~hiwe.outcome.EpisodeArtefacts`) at ``t_stages`` and the
        outcome (``result``: :class:`~hiwe.outcome.EpisodeResult`) at the episode's end."""
        rr = self.rr
        self.set_time(t_stages)
        self.rec.log("log", rr.TextLog(f"instruction: {result.instruction}"))
        if art is not None and art.observation is not None:
            for frame in art.observation.cameras.values():
                self.log_camera(frame)
        if art is not None:
            for view in art.pointed_views or ([art.pointed] if art.pointed is not None else []):
                self.log_points2d(view)
                self.rec.log("log", rr.TextLog(f"pointer ({view.camera}): {view.raw_text}"))
            if art.scene is not None:
                self.log_scene(art.scene)
            if getattr(art, "cloud", None) is not None:
                c = art.cloud
                self.rec.log("world/cloud/fused", rr.Points3D(c.points, colors=c.colors, radii=0.002))
            for i, h in enumerate(getattr(art, "hgm_results", None) or []):
                self.log_hgm(i, h)
            if art.plan is not None:
                self.log_plan("planned", art.plan)
                self.rec.log("log", rr.TextLog(f"plan:\n{art.plan.raw_text}"))
            if art.executed_plan is not None:
                self.log_plan("executed", art.executed_plan)
            self.log_paths(getattr(art, "paths", None) or [])
        text = "SUCCESS" if result.success else f"FAILURE at {result.failed_stage or 'task check'}: " \
                                                 f"{result.failure_reason}"
        self.log_outcome(f"{result.task} seed {result.seed}", text, result.success, self.now())

    def log_outcome(self, title: str, text: str, success: bool, t_end: float) -> None:
        """Send the buffered robot samples, then at ``t_end`` seconds the executed TCP trajectory and the outcome
        (``text`` in the log and, after ``title``, as the ``outcome`` document)."""
        rr = self.rr
        self.flush_robot()
        self.set_time(t_end)
        if len(self.tcp) > 1:
            self.rec.log("world/motion/executed", rr.LineStrips3D([np.asarray(self.tcp)], radii=0.003,
                                                                   colors=[(255, 200, 0)]))
        self.rec.log("log", rr.TextLog(f"outcome: {text}", level="INFO" if success else "ERROR"))
        self.rec.log("outcome", rr.TextDocument(f"{title}: {text}"))

    def log_camera(self, frame) -> None:
        """A :class:`~hiwe.types.CameraFrame`: pose, pinhole, RGB and depth (NaN logged as 0 = invalid)."""
        rr, base = self.rr, f"world/cameras/{frame.name}"
        T = np.asarray(frame.T_world_camera)
        w, h = frame.size
        self.rec.log(base, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]),
                     rr.Pinhole(image_from_camera=np.asarray(frame.K), resolution=[w, h],
                                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.1))
        self.rec.log(f"{base}/rgb", rr.Image(np.asarray(frame.rgb)))
        self.rec.log(f"{base}/depth", rr.DepthImage(np.nan_to_num(np.asarray(frame.depth), nan=0.0), meter=1.0))

    def log_points2d(self, view) -> None:
        """An :class:`~hiwe.types.ObjectPoints2D` on its camera's image, one label per point (its object)."""
        pts, labels, cls = [], [], []
        for k, (name, p) in enumerate(view.points.items()):
            p = np.asarray(p, dtype=float).reshape(-1, 2)
            pts.append(p + 0.5)  # pixel centres (pixel (0, 0) spans [0, 1) in Rerun's image space)
            labels += [name] * len(p)
            cls += [k] * len(p)
        if pts:
            self.rec.log(f"world/cameras/{view.camera}/points",
                         self.rr.Points2D(np.concatenate(pts), labels=labels, class_ids=cls, radii=2.0))

    def log_scene(self, scene) -> None:
        """A :class:`~hiwe.types.SceneDescription`: each object's points, the centres, the obstacles."""
        rr = self.rr
        for k, o in enumerate(scene.objects):
            self.rec.log(f"world/scene/objects/{entity_name(o.name)}",
                         rr.Points3D(_finite(o.points), labels=[o.name], class_ids=k, radii=0.004,
                                     show_labels=False))
        if scene.objects:
            self.rec.log("world/scene/centers", rr.Points3D([o.center for o in scene.objects], radii=0.008,
                                                            labels=[o.name for o in scene.objects]))
        obstacles = _finite(scene.obstacles)
        self.rec.log("world/scene/obstacles", rr.Points3D(obstacles, radii=0.003, colors=[(150, 90, 40)]))

    def log_hgm(self, i: int, h) -> None:
        """The ``i``-th grasp's :class:`~hiwe.grasping.hgm.HGMResult`: crop, target, candidates by outcome, the
        selected grasp and the gripper drawn at it."""
        rr, base = self.rr, f"world/grasp/{i}"
        self.rec.log(f"{base}/crop", rr.Points3D(h.crop.points, colors=h.crop.colors, radii=0.0015))
        self.rec.log(f"{base}/target", rr.Points3D(h.target.points, radii=0.002, colors=[(255, 0, 200)]))
        c = h.candidates
        for name, keep, color in (("kept", h.collision_free, _KEPT), ("rejected", ~h.collision_free, _REJECTED)):
            idx = np.flatnonzero(keep)
            self.rec.log(f"{base}/{name}", rr.Points3D(c.centers[idx], radii=0.002, colors=[color]),
                         rr.Arrows3D(origins=c.centers[idx] - c.poses[idx, :3, 2] * 0.03,
                                     vectors=c.poses[idx, :3, 2] * 0.03, colors=[color]))
        g = h.grasp
        self.rec.log(f"{base}/selected", rr.Points3D([g.pose[:3, 3]], radii=0.006, colors=[_SELECTED],
                                                     labels=[f"grasp {g.object_name}"]))
        self.rec.log(f"{base}/gripper", rr.LineStrips3D(gripper_lines(g.pose, g.width), radii=0.002,
                                                        colors=[_SELECTED]))

    def log_plan(self, which: str, plan) -> None:
        """A :class:`~hiwe.types.Plan`: its waypoints labelled with their step number (and the gripper command or
        grasp that follows), joined in order."""
        from hiwe.types import GripperCommand

        pos, labels = [], []
        for k, s in enumerate(plan.steps):
            if isinstance(s, GripperCommand):
                if labels:
                    labels[-1] += f", then {s.value}"
                continue
            pos.append(np.asarray(s.position, dtype=float))
            labels.append(f"{k + 1}" + (f" grasp {s.grasp}" if s.grasp else "") + (" linear" if s.linear else ""))
        if pos:
            color = (255, 255, 255) if which == "planned" else (0, 220, 255)
            self.rec.log(f"world/plan/{which}", self.rr.Points3D(pos, labels=labels, radii=0.007, colors=[color]),
                         self.rr.LineStrips3D([np.asarray(pos)], radii=0.0015, colors=[color]))

    def close(self) -> None:
        """Send what is buffered, flush and close the file."""
        self.flush_robot()
        self.rec.flush()
        self.rec.disconnect()


def read_recording(path: str | Path) -> dict[str, list[dict]]:
    """An ``.rrd`` file read back with the SDK's own reader: entity path -> its rows in file order, each
    ``{"t": sim_time seconds or None (static), <Archetype:component>: value}``; image and depth buffers are given as
    their byte length (``"<component>:len"``) rather than their contents.

    Raises:
        MissingDependencyError: rerun-sdk is not installed.
        FileNotFoundError: no such file.
    """
    require_rerun()
    import pyarrow as pa
    import rerun.chunk as rc

    if not Path(path).is_file():
        raise FileNotFoundError(f"no recording at {path}")
    rows: dict[str, list[dict]] = {}
    for chunk in rc.RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if ":" in n and not n.startswith("rerun.")]
        times = (rb.column(TIMELINE).cast(pa.int64()).to_pylist() if TIMELINE in rb.schema.names
                 else [None] * rb.num_rows)
        cols = {}
        for n in names:
            if n.endswith(":buffer"):
                cols[n + ":len"] = [None if v is None else sum(len(b) for b in v) for v in rb.column(n).to_pylist()]
            else:
                cols[n] = rb.column(n).to_pylist()
        out = rows.setdefault(chunk.entity_path.lstrip("/"), [])
        for i in range(rb.num_rows):
            out.append({"t": None if times[i] is None else times[i] / 1e9, **{n: c[i] for n, c in cols.items()}})
    return rows


def describe_recording(path: str | Path) -> str:
    """A text table of a recording: each entity, its rows, its simulated-time span and its components."""
    rows = read_recording(path)
    lines = [f"{path}", f"{'entity':44} {'rows':>5}  {'sim_time s':>15}  components"]
    for ent in sorted(rows):
        r = rows[ent]
        ts = [x["t"] for x in r if x["t"] is not None]
        span = f"{min(ts):6.2f} .. {max(ts):6.2f}" if ts else "static"
        comps = sorted({k.split(":")[0] for x in r for k in x if k != "t"})
        lines.append(f"{ent:44} {len(r):5d}  {span:>15}  {', '.join(comps)}")
    return "\n".join(lines)


__all__ = ["RRD_FILE", "TIMELINE", "EpisodeRecording", "blueprint", "describe_recording", "entity_name",
           "gripper_lines", "read_recording", "require_rerun"]
