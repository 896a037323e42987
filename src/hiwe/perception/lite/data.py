"""The lite pointer's training and test data, generated from the task suite's scenes.

This is a training-data generator and reads GROUND TRUTH: the renderer's instance segmentation gives every
answer object's mask, from which the answer points are drawn (:func:`hiwe.perception.lite.samples.answer_points`).
The pointer trained on it never reads masks; it sees the image and the question only.

Per task and scene (one front-camera render with segmentation, after the episode reset and the appearance
randomisation of :mod:`hiwe.perception.lite.appearance`):

- one ``task`` sample: a task instruction, whose answer names every task-relevant object
  (``Task.relevant_objects``) by its entity name. The instruction is the one the episode drew from the task's own
  variants (``phrasing="train"``) or one of the held-out paraphrases :data:`HELDOUT_INSTRUCTIONS`
  (``phrasing="heldout"``), which name the same objects in other words. Skipped (and counted) when a relevant
  object shows fewer than ``min_area`` pixels;
- with ``refer``, the referring samples of that view (:func:`hiwe.perception.refer.scene_samples`: an object
  named by its kind, its colour or its position; train or held-out templates and synonyms by ``phrasing``),
  less the colour expressions whose colour name does not fit the object (:data:`COLOR_TOLERANCE`).

Splits, each a tag of every sample: ``seeds`` (:data:`hiwe.perception.refer.SPLIT_SEEDS`: train and test seeds
never meet), ``phrasing``, ``appearance`` (the config's name, or ``none``) and ``combo``: ``heldout`` when any
answer object's (colour name, kind) pair is in :data:`HELDOUT_COMBOS`, else ``seen``. Each held-out pair's colour
and kind occur in training in other pairings (lime jars, red and blue blocks; teal and orange blocks, red jars).
The combo split holds out the answer objects, not the images: a training image may show a held-out pair as an
object that its answer does not name (a distractor beside the red block).

Generation is deterministic: the same arguments give the same samples (every draw is seeded from the scene seed
and a fixed purpose number).
"""

from __future__ import annotations

import json
import string
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.perception.lite.appearance import (
    HELDOUT_APPEARANCE,
    HELDOUT_TEXTURED_APPEARANCE,
    TRAIN_APPEARANCE,
    TRAIN_TEXTURED_APPEARANCE,
    AppearanceConfig,
    randomized_appearance,
)
from hiwe.perception.lite.paraphrases import HELDOUT_INSTRUCTIONS
from hiwe.perception.lite.samples import DatasetWriter, PointingSample
from hiwe.perception.refer import SPLIT_SEEDS, _noun, entity_colors, scene_samples, scene_seed
from hiwe.tasks.colors import COLORS
from hiwe.types import CameraFrame

PHRASINGS = ("train", "heldout")
#: refer.scene_samples' phrasing key for each of ours.
_REFER_PHRASING = {"train": "train", "heldout": "test"}
#: Pixels a relevant object needs in view for a task sample.
MIN_AREA = 30
#: A ``color`` referring sample is kept only when its object's colour lies within this RGB distance (in [0, 1]) of
#: the colour name it is given (refer's nearest RLBench colour would call the blue box "gray", the beige lid
#: "silver"); the distance is the first geom's, as refer names it.
COLOR_TOLERANCE = 0.25
#: rng purposes: (scene seed, purpose) seeds each draw.
_REFER, _PHRASE, _LOOK = 7, 11, 13

#: (colour name, kind) pairs held out of training (a sample whose answer names one is ``combo: heldout``).
HELDOUT_COMBOS: frozenset[tuple[str, str]] = frozenset({
    ("lime", "block"), ("purple", "block"), ("teal", "jar"), ("orange", "jar"),
})


def fill_instruction(template: str, task) -> str:
    """``template`` with its fields (``{color}``) filled from the task's attributes of those names (its episode
    draw: call after the reset)."""
    fields = [f for _, f, _, _ in string.Formatter().parse(template) if f]
    missing = [f for f in fields if not hasattr(task, f)]
    if missing:
        raise ConfigError(f"task {task.name}: instruction {template!r} needs {', '.join(missing)}, which the task "
                          "does not have")
    return template.format(**{f: getattr(task, f) for f in fields})


def color_fit(world, colors: dict[str, str]) -> dict[str, float]:
    """Entity -> RGB distance between its first geom's colour and the colour name ``colors`` gives it."""
    out = {}
    for ent, name in colors.items():
        geoms = np.flatnonzero(world.geom_entity == world.entity_ids[ent])
        out[ent] = float(np.linalg.norm(world.model.geom_rgba[geoms[0], :3] - np.asarray(COLORS[name])))
    return out


def combo_pairs(targets: Sequence[str], colors: dict[str, str], relevant: Sequence[str]) -> set[tuple[str, str]]:
    """The (colour name, kind) pair of each target entity (entities without a colour left out)."""
    return {(colors[t], _noun(t, relevant)) for t in targets if t in colors}


def _combo_tags(base: dict[str, str], targets: Sequence[str], colors: dict[str, str], relevant: Sequence[str],
                heldout: frozenset[tuple[str, str]] | set[tuple[str, str]]) -> dict[str, str]:
    held = bool(combo_pairs(targets, colors, relevant) & set(heldout))
    return {**base, "combo": "heldout" if held else "seen"}


def _wanted(tags: dict[str, str], exclude_heldout: bool, only_heldout: bool, stats: Counter) -> bool:
    held = tags["combo"] == "heldout"
    if (held and exclude_heldout) or (not held and only_heldout):
        stats["dropped_combo"] += 1
        return False
    return True


@dataclass(frozen=True)
class _Scene:
    """One rendered scene, valid while its task's env stays at it (the next scene resets the env)."""

    name: str
    task: object
    seed: int
    source: str
    instruction: str  # the one the episode drew from the task's own variants
    frame: CameraFrame  # as rendered, with segmentation and depth (read by refer.scene_samples)
    rgb: np.ndarray  # the image the samples carry (pixel noise added)
    colors: dict[str, str]
    fit: dict[str, float]
    relevant: tuple[str, ...]


def _check(split: str, phrasing: str, names: Sequence[str]) -> None:
    if split not in SPLIT_SEEDS:
        raise ConfigError(f"split must be one of {', '.join(SPLIT_SEEDS)}, got {split!r}")
    if phrasing not in PHRASINGS:
        raise ConfigError(f"phrasing must be one of {', '.join(PHRASINGS)}, got {phrasing!r}")
    if phrasing == "heldout":
        missing = [n for n in names if n not in HELDOUT_INSTRUCTIONS]
        if missing:
            raise ConfigError(f"no held-out paraphrases for task(s) {', '.join(missing)}")


def _scenes(names: Sequence[str], split: str, scenes: int, run: int, image_size: int,
            appearance: AppearanceConfig | None, camera: str) -> Iterator[_Scene]:
    """Reset, randomise, render (once), restore: each scene of each task in turn."""
    from hiwe.env import TaskEnv
    from hiwe.sim.world import WorldConfig

    clutter = appearance.clutter[1] if appearance is not None else 0
    for name in names:
        env = TaskEnv(name, WorldConfig(image_size=image_size, cameras=(camera,), clutter=clutter))
        try:
            for i in range(scenes):
                seed = scene_seed(split, run, i)
                drawn = env.reset(seed)
                with randomized_appearance(env.world, appearance, np.random.default_rng([seed, _LOOK]),
                                           cameras=(camera,)) as look:
                    frame = env.world.render(camera, segmentation=True)
                    # after the reset (tasks recolour objects per episode) and the draw (clutter's colours)
                    colors = entity_colors(env.world)
                    fit = color_fit(env.world, colors)
                yield _Scene(name=name, task=env.task, seed=seed, source=f"{name} seed {seed} {camera}",
                             instruction=drawn, frame=frame, rgb=look.finish(frame), colors=colors, fit=fit,
                             relevant=tuple(env.task.relevant_objects))
        finally:
            env.close()


def _scene_samples(sc: _Scene, *, split: str, phrasing: str, look_name: str, refer: bool, exclude_heldout: bool,
                   only_heldout: bool, heldout_combos: frozenset[tuple[str, str]] | set[tuple[str, str]],
                   min_area: int, stats: Counter) -> Iterator[PointingSample]:
    stats["scenes"] += 1
    base_tags = {"seeds": split, "phrasing": phrasing, "appearance": look_name}
    masks = {e: sc.frame.mask(e) for e in sc.relevant}
    if all(int(m.sum()) >= min_area for m in masks.values()):
        if phrasing == "train":
            instruction = sc.instruction
        else:
            options = HELDOUT_INSTRUCTIONS[sc.name]
            pick = int(np.random.default_rng([sc.seed, _PHRASE]).integers(len(options)))
            instruction = fill_instruction(options[pick], sc.task)
        tags = _combo_tags(base_tags, list(masks), sc.colors, sc.relevant, heldout_combos)
        if _wanted(tags, exclude_heldout, only_heldout, stats):
            stats["task"] += 1
            yield PointingSample(image=sc.rgb, instruction=instruction, targets=masks, kind="task", category="task",
                                 source=sc.source, tags=tags)
    else:
        stats["task_not_visible"] += 1
        stats[f"task_not_visible:{sc.name}"] += 1
    if not refer:
        return
    for r in scene_samples(sc.frame, sc.colors, sc.relevant, _REFER_PHRASING[phrasing],
                           np.random.default_rng([sc.seed, _REFER]), sc.source, min_area=min_area):
        if r.category == "color" and sc.fit.get(r.target, np.inf) > COLOR_TOLERANCE:
            stats["refer_color_unclear"] += 1
            continue
        tags = _combo_tags(base_tags, [r.target], sc.colors, sc.relevant, heldout_combos)
        if only_heldout and not r.names_kind and tags["combo"] == "heldout":
            stats["combo_colour_alone"] += 1  # the combo split asks for colour and kind together
            continue
        if _wanted(tags, exclude_heldout, only_heldout, stats):
            stats["refer"] += 1
            yield PointingSample(image=sc.rgb, instruction=r.instruction, targets={r.target: r.mask}, kind="refer",
                                 category=r.category, source=sc.source, tags=tags)


def _combo_flags(split: str, exclude: bool | None, only: bool) -> tuple[bool, bool]:
    if exclude is None:
        exclude = split == "train" and not only
    if exclude and only:
        raise ConfigError("exclude_heldout_combos and only_heldout_combos exclude each other")
    return exclude, only


def generate_pointing(tasks: Sequence[str] | None = None, *, split: str = "train", scenes: int = 10, run: int = 0,
                      image_size: int = 128, appearance: AppearanceConfig | None = None, phrasing: str = "train",
                      refer: bool = True, exclude_heldout_combos: bool | None = None,
                      only_heldout_combos: bool = False,
                      heldout_combos: frozenset[tuple[str, str]] | set[tuple[str, str]] = HELDOUT_COMBOS,
                      camera: str = "front", min_area: int = MIN_AREA, stats: Counter | None = None,
                      ) -> Iterator[PointingSample]:
    """Pointing samples of ``scenes`` episode resets of each task (rendered as they are yielded).

    Args:
        tasks: task names (default: every registered task).
        split: ``train`` or ``test``: the scene seeds (disjoint ranges).
        scenes: scenes per task.
        run: run index (each run has its own seeds).
        image_size: square image size, pixels.
        appearance: the randomisation (:data:`TRAIN_APPEARANCE`, :data:`HELDOUT_APPEARANCE`), None: as rendered.
        phrasing: ``train`` (the tasks' own instructions, refer's train templates) or ``heldout``
            (:data:`HELDOUT_INSTRUCTIONS`, refer's held-out templates and synonyms).
        refer: also yield the view's referring samples.
        exclude_heldout_combos: drop samples whose combo is held out (default: True for ``split="train"``).
        only_heldout_combos: keep only those (the combo test split).
        heldout_combos: the held-out (colour, kind) pairs.
        camera: the camera rendered.
        min_area: pixels an object needs to be an answer object.
        stats: when given, counts are added to it: ``scenes``, ``task``, ``refer`` samples, ``task_not_visible``
            (and per task ``task_not_visible:<task>``), ``dropped_combo``, ``refer_color_unclear`` (colour
            expressions dropped: the object's colour is farther than :data:`COLOR_TOLERANCE` from its name),
            ``combo_colour_alone`` (with ``only_heldout_combos``: expressions naming the colour alone, dropped).
    """
    from hiwe.tasks import TASKS

    names = list(tasks) if tasks else TASKS.names()
    _check(split, phrasing, names)
    exclude, only = _combo_flags(split, exclude_heldout_combos, only_heldout_combos)
    stats = stats if stats is not None else Counter()
    look_name = appearance.name if appearance is not None else "none"
    for sc in _scenes(names, split, scenes, run, image_size, appearance, camera):
        yield from _scene_samples(sc, split=split, phrasing=phrasing, look_name=look_name, refer=refer,
                                  exclude_heldout=exclude, only_heldout=only, heldout_combos=heldout_combos,
                                  min_area=min_area, stats=stats)


#: The training appearances ``hiwe data pointing --look`` chooses from: ``plain`` (table and floor colours, light,
#: camera jitter, noise: data v3) or ``textured`` (the same plus textures and clutter: the shipped checkpoint's
#: data v4).
TRAIN_LOOKS: dict[str, AppearanceConfig] = {"plain": TRAIN_APPEARANCE, "textured": TRAIN_TEXTURED_APPEARANCE}


def pointing_splits(look: str = "plain") -> dict[str, dict]:
    """The standard splits (generate_pointing's arguments besides tasks, scenes, run, image size), the training
    appearance ``look`` of :data:`TRAIN_LOOKS` in ``train`` and the test splits that share it. Each test split
    differs from ``train`` in its seeds and one more factor; only ``test_combo`` holds the held-out combos;
    ``test_appearance`` has the held-out colours, light and camera jitter, ``test_clutter`` those plus held-out
    textures and clutter (:data:`HELDOUT_TEXTURED_APPEARANCE`), whichever the training look. The test splits with
    the training appearance share their scenes (rendered once)."""
    if look not in TRAIN_LOOKS:
        raise ConfigError(f"look must be one of {', '.join(TRAIN_LOOKS)}, got {look!r}")
    seen = TRAIN_LOOKS[look]
    return {
        "train": {"split": "train", "phrasing": "train", "appearance": seen, "exclude_heldout_combos": True},
        "test_seeds": {"split": "test", "phrasing": "train", "appearance": seen, "exclude_heldout_combos": True},
        "test_phrasing": {"split": "test", "phrasing": "heldout", "appearance": seen,
                          "exclude_heldout_combos": True},
        "test_combo": {"split": "test", "phrasing": "train", "appearance": seen, "exclude_heldout_combos": False,
                       "only_heldout_combos": True},
        "test_appearance": {"split": "test", "phrasing": "train", "appearance": HELDOUT_APPEARANCE,
                            "exclude_heldout_combos": True},
        "test_clutter": {"split": "test", "phrasing": "train", "appearance": HELDOUT_TEXTURED_APPEARANCE,
                         "exclude_heldout_combos": True},
    }


#: The standard splits of the ``plain`` look (the shipped checkpoint's; :func:`pointing_splits`).
POINTING_SPLITS: dict[str, dict] = pointing_splits("plain")


def _settings(kwargs: dict) -> dict:
    out = dict(kwargs)
    look = out.get("appearance")
    out["appearance"] = look.name if look is not None else "none"
    return out


def build_pointing_dataset(out_dir: str | Path, *, scenes_per_task: int, image_size: int, version: str,
                           test_scenes_per_task: int | None = None, progress: bool = True,
                           tasks: Sequence[str] | None = None, run: int = 0,
                           splits: Sequence[str] | None = None, n_points: int = 5, min_area: int = MIN_AREA,
                           look: str = "plain") -> dict[str, Path]:
    """Write the standard splits (:func:`pointing_splits` of ``look``) as sub-directories of ``out_dir``, each a
    ``hiwe-pointing`` dataset (:class:`~hiwe.perception.lite.samples.DatasetWriter`), and ``out_dir/index.json``
    (each split's settings, generation counts and sample counts). Splits with the same seeds and appearance share
    one render per scene.

    Args:
        out_dir: the directory.
        scenes_per_task: scenes of each task in the ``train`` split (and in the test splits unless
            ``test_scenes_per_task`` is given).
        test_scenes_per_task: scenes of each task in each test split (default: ``scenes_per_task``).
        image_size: square image size, pixels.
        version: the data version recorded in every manifest.
        progress: a tqdm bar per group of splits that share their scenes.
        tasks: task names (default: every registered task).
        run: run index (seeds).
        splits: which of the standard splits (default: all).
        n_points: answer points per object.
        min_area: pixels an object needs to be an answer object (at 128 px, lamp_on's button and open_wine's cap
            show fewer than 30, so those tasks get no task samples unless it is lowered).
        look: the training appearance (:data:`TRAIN_LOOKS`), recorded in ``index.json``.

    Returns:
        split name -> its directory.
    """
    from tqdm import tqdm

    from hiwe.tasks import TASKS

    table = pointing_splits(look)
    names = list(tasks) if tasks else TASKS.names()
    chosen = list(splits) if splits else list(table)
    unknown = [s for s in chosen if s not in table]
    if unknown:
        raise ConfigError(f"unknown pointing split(s) {', '.join(unknown)}; valid: {', '.join(table)}")
    for s in chosen:
        _check(table[s]["split"], table[s]["phrasing"], names)
    groups: dict[tuple[str, object], list[str]] = {}
    for s in chosen:
        groups.setdefault((table[s]["split"], table[s]["appearance"]), []).append(s)
    root = Path(out_dir)
    root.mkdir(parents=True, exist_ok=True)
    n_test = scenes_per_task if test_scenes_per_task is None else test_scenes_per_task
    if scenes_per_task < 1 or n_test < 1:
        raise ConfigError(f"scenes per task must be >= 1, got {scenes_per_task} (train) and {n_test} (test)")
    index = {"format": "hiwe-pointing-splits", "data_version": str(version), "tasks": names,
             "scenes_per_task": scenes_per_task, "test_scenes_per_task": n_test, "image_size": image_size, "run": run,
             "min_area": min_area, "look": look,
             "splits": {}}
    out: dict[str, Path] = {}
    for (seeds, look), members in groups.items():
        n_scenes = scenes_per_task if seeds == "train" else n_test
        stats = {m: Counter() for m in members}
        writers = {m: DatasetWriter(root / m, version=version, n_points=n_points) for m in members}
        opts = {}
        for m in members:
            kw = table[m]
            exclude, only = _combo_flags(seeds, kw.get("exclude_heldout_combos"), kw.get("only_heldout_combos", False))
            opts[m] = {"split": seeds, "phrasing": kw["phrasing"], "look_name": look.name if look else "none",
                       "refer": True, "exclude_heldout": exclude, "only_heldout": only,
                       "heldout_combos": HELDOUT_COMBOS, "min_area": min_area, "stats": stats[m]}
        try:
            with tqdm(total=len(names) * n_scenes, desc=" + ".join(members), unit="scene",
                      disable=not progress) as bar:
                for sc in _scenes(names, seeds, n_scenes, run, image_size, look, "front"):
                    for m in members:
                        for sample in _scene_samples(sc, **opts[m]):
                            writers[m].add(sample)
                    bar.update(1)
        except BaseException:
            for w in writers.values():
                w.abort()
            raise
        for m in members:
            settings = _settings(table[m])
            extra = {"settings": settings, "tasks": names, "scenes_per_task": n_scenes,
                     "image_size": image_size, "run": run, "min_area": min_area, "stats": dict(stats[m])}
            writers[m].close(extra)
            index["splits"][m] = {"path": m, "settings": settings, "stats": dict(stats[m]),
                                  "counts": writers[m].counts}
            out[m] = root / m
    (root / "index.json").write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")
    return {m: out[m] for m in chosen}
