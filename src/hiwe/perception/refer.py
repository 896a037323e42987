"""A referring dataset generated from the task suite's scenes: (image, referring expression, target mask).

Each sample is one camera view (the front camera by default) of a task's episode reset, rendered with instance
segmentation, and an expression naming one visible object by

- ``name``: its kind, when it is the only one of its kind in view ("the target");
- ``color``: colour and kind, when that pair is unique ("the lime block"); in the train phrasing also the colour
  alone when no other object in view has it ("the lime one"), so that colour is learnt apart from the kind;
- ``position``: its place among the objects of its kind (or all objects): leftmost/rightmost in the image, or
  nearest to/farthest from the camera, only where the margin to the runner-up is clear.

Splits: ``train`` and ``test`` differ in their scene seeds (disjoint ranges) and their phrasings (each
category has its own train and held-out test templates, and kinds their own synonyms: "toy block" vs "cube").
Generation is deterministic: (task, split, run, scene index) fixes the seed and the phrasing. A few thousand
samples take minutes (one render of one camera per scene).
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from hiwe.errors import ConfigError
from hiwe.tasks.colors import COLORS
from hiwe.types import CLUTTER_PREFIX, CameraFrame

#: First scene seed of each split (runs and scenes count up from here; the ranges never meet). Both lie above the
#: evaluation's episode seeds of seed groups 0 .. 49 (``hiwe.eval.config.episode_seed``: group * 10,000 + episode),
#: so a pointer trained on generated scenes is never evaluated on one of them in a Table 1 run.
SPLIT_SEEDS = {"train": 500_000, "test": 1_000_000}
#: Scenes per run at most (run r uses seeds base + r * RUN_STRIDE + i; train runs 0 .. 4).
RUN_STRIDE = 100_000
CATEGORIES = ("name", "color", "position")

#: Train templates are written apart from the held-out ones and share none of their distinctive words ("in the
#: scene", "on the table", "that is", "coloured", "furthest", "end", "viewer", "front", "back") nor their synonyms
#: (a test checks it): held-out phrasings measure what carries over to wording never trained on.
_TEMPLATES: dict[str, dict[str, tuple[str, ...]]] = {
    "name": {"train": ("the {noun}", "{noun}", "a {noun}", "the {noun} here", "that {noun}", "the only {noun}",
                       "the {noun} you can see", "the single {noun} in view"),
             "test": ("the {noun} in the scene", "the {noun} on the table")},
    "color": {"train": ("the {color} {noun}", "{color} {noun}", "a {color} {noun}", "the {noun} in {color}",
                        "the {noun} painted {color}", "the {color} {noun} here"),
              "test": ("the {noun} that is {color}", "the {color}-coloured {noun}")},
    "left": {"train": ("the leftmost {noun}", "the {noun} on the far left", "the {noun} on the left",
                       "the left {noun}", "the {noun} most to the left", "the {noun} on the left side",
                       "the {noun} left of the others"),
             "test": ("the {noun} furthest to the left", "the {noun} at the left end")},
    "right": {"train": ("the rightmost {noun}", "the {noun} on the far right", "the {noun} on the right",
                        "the right {noun}", "the {noun} most to the right", "the {noun} on the right side",
                        "the {noun} right of the others"),
              "test": ("the {noun} furthest to the right", "the {noun} at the right end")},
    "near": {"train": ("the {noun} closest to the camera", "the nearest {noun}", "the closest {noun}",
                       "the {noun} nearest the camera", "the {noun} closest to me", "the {noun} nearest to us",
                       "the {noun} nearer to the camera than the others"),
             "test": ("the {noun} nearest to the viewer", "the {noun} in the front")},
    "far": {"train": ("the {noun} farthest from the camera", "the farthest {noun}", "the most distant {noun}",
                      "the {noun} farthest from me", "the {noun} most distant from the camera",
                      "the {noun} farthest away", "the {noun} behind the others"),
            "test": ("the {noun} furthest from the viewer", "the {noun} at the back")},
}
#: Held-out synonyms replace a kind always; train synonyms replace it in :data:`TRAIN_SYNONYM_P` of expressions.
_SYNONYMS: dict[str, dict[str, str | tuple[str, ...]]] = {
    "train": {"block": ("toy block", "building block"), "target": ("target zone", "goal marker"),
              "object": ("thing", "one")},
    "test": {"block": "cube", "target": "target pad", "object": "item"},
}
TRAIN_SYNONYM_P = 0.3
#: What the pointer is asked (the expression is filled in).
INSTRUCTION = "Point at {expression}."


@dataclass(frozen=True)
class ReferringSample:
    """One referring sample.

    Attributes:
        frame: the image (with PRIVILEGED segmentation, read only by the oracle ceiling).
        expression: the referring expression ("the lime block").
        instruction: what a pointer is asked ("Point at the lime block.").
        mask: (H, W) bool target mask.
        target: the target's entity name in ``frame.id_to_name`` (the oracle points at it).
        category: the expression's category (``name``, ``color``, ``position``; a split for RoboRefIt, the
            question category for Where2Place).
        source: where it came from ("put_block seed 1000003", a file path).
        targets: for a question about several objects (a task instruction): object name -> (H, W) bool mask;
            the sample is then scored per named object (:func:`hiwe.perception.benchmark.score_sample`), ``mask``
            is their union and ``target`` the first. None: one object, ``mask``.
        names_kind: False for an expression that names the colour alone ("the lime one": the train phrasing only).
    """

    frame: CameraFrame
    expression: str
    instruction: str
    mask: np.ndarray
    target: str
    category: str
    source: str
    targets: dict[str, np.ndarray] | None = None
    names_kind: bool = True


@dataclass(frozen=True)
class _Obj:
    entity: str
    noun: str
    color: str
    mask: np.ndarray
    u: float
    depth: float
    target: bool = True


def color_name(rgba: np.ndarray) -> str:
    """The nearest RLBench colour name to an RGB(A) value in [0, 1]."""
    rgb = np.asarray(rgba, dtype=float)[:3]
    return min(COLORS, key=lambda c: float(np.sum((np.asarray(COLORS[c]) - rgb) ** 2)))


def _noun(entity: str, relevant: Sequence[str]) -> str:
    base = re.sub(r"\s*\d+$", "", entity).strip()
    if base == "distractor" and relevant:  # pick_and_lift-style distractors are the same kind as the target
        base = _noun(relevant[0], ())
    words = [w for w in base.split() if w not in COLORS]
    return " ".join(words) or base


def _phrase(rng: np.random.Generator, key: str, split: str, **fields: str) -> str:
    options = _TEMPLATES[key][split]
    noun = fields.get("noun", "")
    synonym = _SYNONYMS[split].get(noun, noun)
    if isinstance(synonym, tuple):  # train: sometimes one of the kind's other words
        synonym = synonym[int(rng.integers(len(synonym)))] if rng.random() < TRAIN_SYNONYM_P else noun
    fields["noun"] = synonym
    return options[int(rng.integers(len(options)))].format(**fields)


def scene_samples(frame: CameraFrame, colors: dict[str, str], relevant: Sequence[str], split: str,
                  rng: np.random.Generator, source: str, min_area: int = 30, u_margin: float = 0.06,
                  depth_margin: float = 0.03) -> list[ReferringSample]:
    """Referring samples for one rendered view.

    Args:
        frame: the view, with segmentation.
        colors: entity -> colour name.
        relevant: the task's relevant objects (to name distractors' kind). Clutter entities (``clutter 0``, ...:
            the data generator's distractors, :data:`hiwe.types.CLUTTER_PREFIX`) are never named but count as
            competitors: "the lime one" needs no lime clutter, "the leftmost object" no clutter further left.
        split: ``train`` or ``test`` (phrasings).
        rng: chooses among phrasings and position relations.
        source: recorded in each sample.
        min_area: pixels an object needs to be used (and to count as a competitor).
        u_margin: position relations left/right need this gap to the runner-up, as a fraction of the width.
        depth_margin: near/far need this gap in median depth, metres.
    """
    if split not in SPLIT_SEEDS:
        raise ConfigError(f"split must be one of {', '.join(SPLIT_SEEDS)}, got {split!r}")
    objs: list[_Obj] = []
    for eid, ent in sorted(frame.id_to_name.items()):
        if ent in ("table", "robot") or ent not in colors:
            continue
        m = frame.segmentation == eid
        if int(m.sum()) < min_area:
            continue
        vv, uu = np.nonzero(m)
        d = frame.depth[vv, uu]
        objs.append(_Obj(ent, _noun(ent, relevant), colors[ent], m, float(uu.mean()),
                         float(np.nanmedian(d)) if np.isfinite(d).any() else np.nan,
                         target=not ent.startswith(CLUTTER_PREFIX + " ")))
    w = frame.size[0]
    out: list[ReferringSample] = []

    def add(obj: _Obj, category: str, expression: str, names_kind: bool = True) -> None:
        out.append(ReferringSample(frame=frame, expression=expression,
                                   instruction=INSTRUCTION.format(expression=expression), mask=obj.mask,
                                   target=obj.entity, category=category, source=source, names_kind=names_kind))

    for o in objs:
        if not o.target:
            continue
        same = [p for p in objs if p.noun == o.noun]
        if len(same) == 1:
            add(o, "name", _phrase(rng, "name", split, noun=o.noun))
        if sum(p.noun == o.noun and p.color == o.color for p in objs) == 1:
            add(o, "color", _phrase(rng, "color", split, noun=o.noun, color=o.color))
        if split == "train" and sum(p.color == o.color for p in objs) == 1:
            # the colour without the kind ("the lime one"): colour learnt apart from the kind it came with
            add(o, "color", _phrase(rng, "color", split, noun="object", color=o.color), names_kind=False)
        group, noun = (same, o.noun) if len(same) >= 2 else (objs, "object")
        if len(group) < 2:
            continue
        others = [p for p in group if p is not o]
        rel = []
        if o.u + u_margin * w <= min(p.u for p in others):
            rel.append("left")
        if o.u - u_margin * w >= max(p.u for p in others):
            rel.append("right")
        if np.isfinite(o.depth) and all(np.isfinite(p.depth) for p in others):
            if o.depth + depth_margin <= min(p.depth for p in others):
                rel.append("near")
            if o.depth - depth_margin >= max(p.depth for p in others):
                rel.append("far")
        if rel:
            add(o, "position", _phrase(rng, rel[int(rng.integers(len(rel)))], split, noun=noun))
    return out


def scene_seed(split: str, run: int, index: int) -> int:
    """The episode seed of scene ``index`` of run ``run`` in ``split``."""
    if split not in SPLIT_SEEDS:
        raise ConfigError(f"split must be one of {', '.join(SPLIT_SEEDS)}, got {split!r}")
    if not 0 <= index < RUN_STRIDE:
        raise ConfigError(f"at most {RUN_STRIDE} scenes per run")
    return SPLIT_SEEDS[split] + run * RUN_STRIDE + index


def entity_colors(world) -> dict[str, str]:
    """Entity -> colour name of its first geom, for every task entity of a world (table and robot left out)."""
    out = {}
    for ent, eid in world.entity_ids.items():
        if ent in ("table", "robot"):
            continue
        geoms = np.flatnonzero(world.geom_entity == eid)
        if len(geoms):
            out[ent] = color_name(world.model.geom_rgba[geoms[0]])
    return out


def generate(tasks: Sequence[str] | None = None, split: str = "test", run: int = 0, scenes: int = 10,
             camera: str = "front", image_size: int = 256) -> Iterator[ReferringSample]:
    """Referring samples of ``scenes`` episode resets of each task, for one run (rendered as they are yielded).

    Args:
        tasks: task names (default: every registered task).
        split: ``train`` or ``test``: disjoint seeds and phrasings.
        run: run index (each run has its own seeds).
        scenes: scenes per task.
        camera: which camera renders the views.
        image_size: square image size, pixels.
    """
    from hiwe.env import TaskEnv
    from hiwe.sim.world import WorldConfig
    from hiwe.tasks import TASKS

    names = list(tasks) if tasks else TASKS.names()
    for name in names:
        env = TaskEnv(name, WorldConfig(image_size=image_size, cameras=(camera,)))
        try:
            for i in range(scenes):
                seed = scene_seed(split, run, i)
                env.reset(seed)
                frame = env.world.render(camera, segmentation=True)
                # Colours are read after the reset: tasks recolour their distractors per episode.
                colors = entity_colors(env.world)
                rng = np.random.default_rng([seed, 7])
                yield from scene_samples(frame, colors, env.task.relevant_objects, split, rng,
                                         f"{name} seed {seed} {camera}")
        finally:
            env.close()
