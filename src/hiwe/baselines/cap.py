"""Code-as-Policies (CaP, Liang et al. 2023) as a method of the evaluation harness: ``hiwe eval --method cap``.

The language model (the selected planner backend: ``--planner.backend openai`` / ``hf`` and its section) reads a
few-shot prompt in CaP's style (the API as comments, then ``objects = [...]`` / ``# instruction`` / code examples)
and writes a Python program against fixed primitives:

- **perception (PRIVILEGED)**: ``get_obj_names()``, ``get_obj_pos(name)`` (bounding-box centre), ``get_obj_bbox(name)``
  (``[[x_min, y_min, z_min], [x_max, y_max, z_max]]``), ``get_obj_yaw(name)`` (degrees), ``get_ee_pos()``: object
  states from the simulator (:mod:`hiwe.baselines.objects`), as in the CaP paper's simulated protocol;
- **actions**: ``pick``, ``place_on``, ``place_at``, ``push``, ``move_to``, ``open_gripper``, ``close_gripper``
  (:mod:`hiwe.baselines.actions`).

The program runs in the restricted interpreter (:mod:`hiwe.baselines.interpreter`), never ``exec``; its actions
become one plan in the HiWE plan protocol (at most :data:`MAX_WAYPOINTS` waypoints), validated by
:func:`hiwe.planning.protocol.parse_plan` and executed by the IK + OMPL motion stack. A refused, stopped or failed
program is fed back to the model for another attempt (the planner's ``plan_retries``).

Differences from the original: CaP interleaves perception and actions while the program runs; here the perception
queries read the object states at the episode's start and the actions are executed after the program has finished
(so a program cannot react to what its own actions did). The object states come from the simulator, as in CaP's
simulated tabletop; CaP's real-robot perception (a ViLD detector) is not reproduced.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hiwe.baselines.actions import ActionLog
from hiwe.baselines.interpreter import InterpreterLimits, run_program
from hiwe.baselines.objects import ObjectState, object_states
from hiwe.baselines.program_planner import ProgramPlanner, extract_program
from hiwe.errors import ProgramRuntimeError
from hiwe.types import Plan, SceneDescription, SceneObject, Workspace

#: Waypoints a CaP program's plan may hold (the 3DLLM's limit is 20; CaP has none, multi-step programs need more).
MAX_WAYPOINTS = 60

SYSTEM_PROMPT = """\
You write Python 3 programs that control a robot arm with a parallel gripper above a table.
The functions below already exist; call them directly. Do not import anything (math and np, a subset of numpy, are \
available); do not define classes; write only code.
Frame: metres, x forward from the robot base, y to the left, z up; the table top is z = 0.

# perception
# get_obj_names() -> the names of the objects on the table (a list of strings).
# get_obj_pos(name) -> [x, y, z], the centre of the object's bounding box.
# get_obj_bbox(name) -> [[x_min, y_min, z_min], [x_max, y_max, z_max]].
# get_obj_yaw(name) -> the object's rotation about z, degrees.
# get_ee_pos() -> [x, y, z] of the gripper's tool centre point.
# actions (executed in order after the program has finished)
# pick(name) -> grasp the object from above and lift it.
# place_on(name) -> put the held object down on top of another object and release it.
# place_at(pos) -> put the held object down with its bottom at pos = [x, y, z] and release it.
# push(name, target_pos) -> push the object along the table until its centre is over target_pos = [x, y].
# move_to(pos, yaw=None, linear=False) -> move the tool centre point to pos = [x, y, z]; with a yaw (degrees) \
the gripper points straight down.
# open_gripper(), close_gripper()

Examples:

objects = ['blue block', 'yellow bowl', 'green block']
# put the blue block in the yellow bowl.
pick('blue block')
place_on('yellow bowl')

objects = ['red block', 'green block', 'blue block']
# stack the blocks with the red one on top.
pick('green block')
place_on('blue block')
pick('red block')
place_on('green block')

objects = ['cube', 'goal patch']
# slide the cube onto the goal patch.
goal = get_obj_pos('goal patch')
push('cube', [goal[0], goal[1]])

objects = ['apple', 'plate', 'banana']
# move the fruit that is farthest from the plate 10 cm to the left.
plate = np.array(get_obj_pos('plate'))
fruits = ['apple', 'banana']
dists = [np.linalg.norm(np.array(get_obj_pos(f))[:2] - plate[:2]) for f in fruits]
far = fruits[int(np.argmax(dists))]
pos = get_obj_pos(far)
pick(far)
place_at([pos[0], pos[1] + 0.10, 0.0])

objects = ['mug']
# lift the mug by 20 cm.
pick('mug')
p = get_ee_pos()
move_to([p[0], p[1], p[2] + 0.10], linear=True)
"""


def cap_user_message(instruction: str, names: list[str]) -> str:
    """The user message: the scene's objects and the instruction, as in CaP's prompts."""
    text = instruction.strip().rstrip(".")
    return f"objects = {names!r}\n# {text}."


class CaPPlanner(ProgramPlanner):
    """The language model of the CaP baseline (see the module docstring); :meth:`begin` sets the episode's state.

    Args:
        inner: the language-model planner backend whose client, cache and retries are used.
        limits: the interpreter's limits for every program.
    """

    method = "cap"

    def __init__(self, inner: object, limits: InterpreterLimits | None = None) -> None:
        super().__init__(inner, limits)
        self.objects: dict[str, ObjectState] = {}
        self.tcp = np.zeros(3)

    def begin(self, objects: dict[str, ObjectState], tcp: np.ndarray) -> None:
        """The episode's PRIVILEGED object states and TCP position (world frame, metres), read by the primitives."""
        self.objects, self.tcp = objects, np.asarray(tcp, dtype=float).copy()
        self.programs, self.printed = [], []

    def messages(self, scene: SceneDescription) -> list[dict[str, str]]:  # type: ignore[override]
        names = [o.name for o in scene.objects]
        return [{"role": "system", "content": SYSTEM_PROMPT},
                {"role": "user", "content": cap_user_message(scene.instruction, names)}]

    def perception(self, log: ActionLog) -> dict[str, Any]:
        """The PRIVILEGED perception primitives over the episode's object states; ``get_ee_pos`` follows the
        program's own moves in ``log`` (its actions are executed afterwards, in order)."""

        def get_obj_names() -> list[str]:
            return sorted(self.objects)

        def get_obj_pos(name: str) -> list[float]:
            return [round(float(v), 4) for v in log.obj(name).center]

        def get_obj_bbox(name: str) -> list[list[float]]:
            o = log.obj(name)
            return [[round(float(v), 4) for v in o.lo], [round(float(v), 4) for v in o.hi]]

        def get_obj_yaw(name: str) -> float:
            return round(log.obj(name).yaw_deg, 2)

        def get_ee_pos() -> list[float]:
            return [round(float(v), 4) for v in log.tcp]

        return {"get_obj_names": get_obj_names, "get_obj_pos": get_obj_pos, "get_obj_bbox": get_obj_bbox,
                "get_obj_yaw": get_obj_yaw, "get_ee_pos": get_ee_pos}

    def parse_answer(self, content: str, scene: SceneDescription) -> Plan:  # type: ignore[override]
        """Run the answer's program; its actions as a validated plan.

        Raises:
            ProgramError: the program was refused, stopped at a limit, or failed (also: it did no action).
            PlanningError: its plan breaks a rule of the plan protocol (workspace, waypoint count...).
        """
        from hiwe.planning.protocol import parse_plan

        program = extract_program(content)
        self.programs.append(program)
        log = ActionLog(self.objects, self.tcp)
        prims = {**self.perception(log), **log.primitives()}
        result = run_program(program, prims, limits=self.limits)
        self.printed = list(result.printed)
        if not log.lines:
            raise ProgramRuntimeError("the program did no action (call pick, place_on, push, move_to...)")
        return parse_plan("\n".join(log.lines), Workspace(), max_waypoints=MAX_WAYPOINTS)


def scene_of(objects: dict[str, ObjectState], instruction: str, tcp: np.ndarray,
             gripper_open: bool) -> SceneDescription:
    """A :class:`~hiwe.types.SceneDescription` of the PRIVILEGED object states (each object its bounding box's 8
    corners), what the program planners are given as their scene."""
    objs = []
    for o in objects.values():
        corners = np.array([[x, y, z] for x in (o.lo[0], o.hi[0]) for y in (o.lo[1], o.hi[1])
                            for z in (o.lo[2], o.hi[2])])
        objs.append(SceneObject(name=o.name, points=corners, center=o.center, extent=o.size))
    return SceneDescription(instruction=instruction, objects=tuple(sorted(objs, key=lambda s: s.name)),
                            obstacles=np.zeros((0, 3)), workspace=Workspace(), gripper_open=bool(gripper_open),
                            tcp_position=np.asarray(tcp, dtype=float))


class ProgramAgent:
    """Runs episodes of a program baseline (the :class:`~hiwe.pipeline.HiWEAgent` interface): read the PRIVILEGED
    object states, ask the model for a program, run it, execute its plan with the IK + OMPL stack (motions checked
    against the simulator's scene, PRIVILEGED, as the BC policy's), judge.

    Args:
        config: the agent configuration (:class:`hiwe.pipeline.AgentConfig`): ``planner`` (the language model),
            ``program`` (the interpreter's limits), ``motion``.
    """

    method = ""
    planner_class: type[ProgramPlanner] = ProgramPlanner

    def __init__(self, config) -> None:
        from hiwe.planning.base import make_planner_from_config

        self.config = config
        self.planner = self.planner_class(make_planner_from_config(config.planner), config.program)

    def _begin(self, world) -> SceneDescription:  # pragma: no cover - each baseline defines it
        raise NotImplementedError

    def run_episode(self, env, seed: int, *, instruction: str | None = None, on_frame=None, frame_every: int = 25,
                    on_step=None):
        """One episode: returns (EpisodeResult, EpisodeArtefacts); a HiWEError ends it with that stage recorded."""
        from hiwe.errors import HiWEError, failure_from_exception, task_check_failure
        from hiwe.motion.plan_executor import execute_plan
        from hiwe.outcome import EpisodeArtefacts, EpisodeResult, frame_stepper

        sampled = env.reset(seed)
        instruction = instruction or sampled
        world = env.world
        rng = np.random.default_rng(seed)
        timings: dict[str, float] = {"observe": 0.0, "plan": 0.0, "motion": 0.0}
        art = EpisodeArtefacts()
        step_cb = frame_stepper(on_step, on_frame, frame_every)
        if on_step is not None:
            on_step(world)
        if on_frame is not None:
            on_frame(world.render_rgb("front"))
        sim0, failure, trace = world.data.time, None, None
        t0 = time.perf_counter()
        try:
            scene = self._begin(world, instruction)
            art.scene = scene
            t1 = time.perf_counter()
            timings["observe"] = t1 - t0
            trace = self.planner.plan_with_trace(scene, rng=rng)
            timings["plan"] = time.perf_counter() - t1
            if trace.error is not None:
                raise trace.error
            art.plan = art.executed_plan = trace.plan
            art.segments, art.paths = [], []
            t2 = time.perf_counter()
            try:
                execute_plan(world, trace.plan, self.config.motion, rng=rng, on_step=step_cb, frame_every=1,
                             segments=art.segments, paths=art.paths)
            finally:
                timings["motion"] = time.perf_counter() - t2
        except HiWEError as e:
            failure = failure_from_exception(e)
        ev = env.evaluate()
        success = ev.success and failure is None
        if failure is None and not success:
            failure = task_check_failure(ev.reason)
        info: dict[str, Any] = {**ev.info, "policy": self.method, "grasp_mode": world.config.grasp_mode,
                                "planner": self.planner.name, "model": self.planner.model_name,
                                "programs": list(self.planner.programs)}
        if trace is not None:
            info["answers"] = [a.completion.content for a in trace.attempts]
            info["attempt_errors"] = [a.error for a in trace.attempts if a.error]
        if self.planner.printed:
            info["printed"] = list(self.planner.printed)
        if art.plan is not None:
            info["plan_text"] = art.plan.raw_text
        if art.segments is not None:
            info["segments"] = art.segments
        result = EpisodeResult(task=env.task.name, seed=int(seed), instruction=instruction, success=success,
                               failure=failure, timings_s=timings, sim_time_s=float(world.data.time - sim0),
                               info=info)
        return result, art


class CaPAgent(ProgramAgent):
    """``--method cap``: Code-as-Policies over PRIVILEGED object states (see the module docstring)."""

    method = "cap"
    planner_class = CaPPlanner

    def _begin(self, world, instruction: str) -> SceneDescription:
        objects = object_states(world)
        tcp = world.tcp_pose()[:3, 3]
        self.planner.begin(objects, tcp)
        return scene_of(objects, instruction, tcp, world.gripper_open)
