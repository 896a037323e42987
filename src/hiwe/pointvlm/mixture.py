"""``hiwe data build-mixture``: a PointVLM training mixture from a YAML recipe, as sharded JSONL with a manifest.

A recipe (``recipes/paper.yaml`` is the paper's; ``no_vqa``, ``no_lvis``, ``no_pixel``, ``no_sim`` and
``no_robo`` are it less one source, Table 3's ablations)::

    name: paper
    seed: 0
    total: 1000000            # only needed when a source gives a weight
    n_points: 5               # points drawn inside each mask
    shard_size: 5000
    target: {family: qwen2_5_vl, min_pixels: 3136, max_pixels: 262144}
    sources:
      - {name: pixel, reader: robopoint, path: "${data_root}/robopoint/robopoint_1432k.json", count: 347000,
         options: {image_root: "${data_root}/robopoint/images"}}
      - {name: vqa, reader: tdiuc, path: "${data_root}/TDIUC", weight: 1.0}
      - {name: sim, reader: hiwe, path: "${data_root}/hiwe_pointing/train", count: all}

Each source's readers are :mod:`hiwe.pointvlm.readers`'. ``count`` draws that many records uniformly (a seeded
reservoir over the source's stream, so memory holds only the draw); a source with fewer records is upsampled with
replacement to its count, and the manifest says so. ``weight`` shares ``total`` less the explicit counts among
the weighted sources in proportion (largest remainders rounded up, so the shares add up to it exactly).
``count: all`` takes every record once. ``${data_root}`` is replaced by ``--data_root``.

Output::

    out/manifest.json          format, recipe (resolved), target, per source: requested, available, written,
                               upsampled, the reader's skip report; shards with record counts and sha256
    out/data/shard-NNNNN.jsonl  the rendered records (:func:`hiwe.pointvlm.records.render`), sources interleaved
                               in a seeded order
"""

from __future__ import annotations

import hashlib
import json
import math
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError
from hiwe.pointvlm.records import ReadReport, Record, Target, render

FORMAT, FORMAT_VERSION = "hiwe-pointvlm-mixture", 1
RECIPES_DIR = Path(__file__).parent / "recipes"
#: Table 3's ablations: the paper's recipe less the source of that name
ABLATIONS = {"no_vqa": "vqa", "no_lvis": "lvis", "no_pixel": "pixel", "no_sim": "sim", "no_robo": "robo"}


@dataclass(frozen=True)
class SourceSpec:
    """One source of a recipe: its name, reader, path, and how many records (``count``: a number or ``all``;
    or ``weight``), with the reader's own ``options``."""

    name: str
    reader: str
    path: str
    count: int | str | None = None
    weight: float | None = None
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Recipe:
    """A mixture recipe (see the module docstring)."""

    name: str
    sources: tuple[SourceSpec, ...]
    seed: int = 0
    total: int | None = None
    n_points: int = 5
    shard_size: int = 5000
    target: Target = Target()

    def counts(self) -> dict[str, int | None]:
        """Source name -> records to write (None: all of them), weights resolved against ``total``."""
        fixed = {s.name: s.count for s in self.sources if s.count is not None}
        weighted = {s.name: float(s.weight) for s in self.sources if s.count is None}
        out: dict[str, int | None] = {n: None if c == "all" else int(c) for n, c in fixed.items()}
        if weighted:
            if self.total is None:
                raise ConfigError(f"recipe {self.name!r}: sources {', '.join(weighted)} give a weight, so the "
                                  "recipe needs a total")
            left = self.total - sum(c for c in out.values() if c is not None)
            if left < 0:
                raise ConfigError(f"recipe {self.name!r}: the counts exceed total {self.total}")
            norm = sum(weighted.values())
            share = {n: left * w / norm for n, w in weighted.items()}
            floor = {n: int(math.floor(v)) for n, v in share.items()}
            by_rest = sorted(share, key=lambda n: floor[n] - share[n])  # largest remainder first (stable)
            for n in by_rest[: left - sum(floor.values())]:
                floor[n] += 1
            out |= floor
        return {s.name: out[s.name] for s in self.sources}


def _substitute(value, data_root: str):
    if isinstance(value, str):
        return value.replace("${data_root}", data_root)
    if isinstance(value, dict):
        return {k: _substitute(v, data_root) for k, v in value.items()}
    if isinstance(value, list):
        return [_substitute(v, data_root) for v in value]
    return value


def parse_recipe(data: dict, data_root: str = ".") -> Recipe:
    """A :class:`Recipe` from its YAML tree.

    Raises:
        ConfigError: a missing or unknown field, an unknown reader, a source with both or neither of count and
            weight, duplicate source names.
    """
    from hiwe.pointvlm.readers import readers

    if not isinstance(data, dict) or not isinstance(data.get("sources"), list) or not data["sources"]:
        raise ConfigError("a recipe needs a non-empty list of sources")
    known = {"name", "sources", "seed", "total", "n_points", "shard_size", "target"}
    if set(data) - known:
        raise ConfigError(f"unknown recipe field(s) {', '.join(sorted(set(data) - known))}")
    data = _substitute(data, str(data_root))
    sources, names = [], set()
    for i, s in enumerate(data["sources"]):
        if not isinstance(s, dict) or not all(k in s for k in ("name", "reader", "path")):
            raise ConfigError(f"recipe source {i}: needs name, reader and path")
        if set(s) - {"name", "reader", "path", "count", "weight", "options"}:
            raise ConfigError(f"recipe source {s['name']!r}: unknown field(s) {set(s) - {'name', 'reader', 'path'}}")
        if s["reader"] not in readers():
            raise ConfigError(f"recipe source {s['name']!r}: unknown reader {s['reader']!r}; valid: "
                              f"{', '.join(readers())}")
        if ("count" in s) == ("weight" in s):
            raise ConfigError(f"recipe source {s['name']!r}: give exactly one of count and weight")
        count = s.get("count")
        if count is not None and count != "all" and (not isinstance(count, int) or count < 1):
            raise ConfigError(f"recipe source {s['name']!r}: count must be a positive integer or 'all'")
        if "weight" in s and not (isinstance(s["weight"], (int, float)) and s["weight"] > 0):
            raise ConfigError(f"recipe source {s['name']!r}: weight must be > 0")
        if s["name"] in names:
            raise ConfigError(f"recipe: two sources are named {s['name']!r}")
        names.add(s["name"])
        sources.append(SourceSpec(str(s["name"]), s["reader"], str(s["path"]), count, s.get("weight"),
                                  dict(s.get("options") or {})))
    target = Target(**(data.get("target") or {}))
    return Recipe(name=str(data.get("name", "recipe")), sources=tuple(sources), seed=int(data.get("seed", 0)),
                  total=data.get("total"), n_points=int(data.get("n_points", 5)),
                  shard_size=int(data.get("shard_size", 5000)), target=target)


def load_recipe(recipe: str, data_root: str = ".") -> Recipe:
    """A named recipe (``paper``, ``mini``, an ablation of :data:`ABLATIONS`) or a YAML file's."""
    import yaml

    drop = ABLATIONS.get(recipe)
    file = RECIPES_DIR / f"{'paper' if drop else recipe}.yaml"
    if not file.is_file():
        file = Path(recipe).expanduser()
        if not file.is_file():
            named = sorted([p.stem for p in RECIPES_DIR.glob("*.yaml")] + list(ABLATIONS))
            raise ConfigError(f"no recipe {recipe!r}: neither a named recipe ({', '.join(named)}) nor a YAML file")
    data = yaml.safe_load(file.read_text(encoding="utf-8"))
    if drop:
        data = {**data, "name": recipe, "sources": [s for s in data["sources"] if s.get("name") != drop]}
    return parse_recipe(data, data_root)


def _draw(stream, count: int | None, rng: np.random.Generator) -> tuple[list[Record], int]:
    """(drawn records, records available): every record (count None) or a uniform reservoir of ``count``."""
    kept: list[Record] = []
    seen = 0
    for rec in stream:
        seen += 1
        if count is None or len(kept) < count:
            kept.append(rec)
        else:
            j = int(rng.integers(0, seen))
            if j < count:
                kept[j] = rec
    return kept, seen


def build_mixture(recipe: Recipe, output_dir: str | Path, *, command: str = "", progress: bool = False) -> dict:
    """Read every source of ``recipe``, draw its count, render for the recipe's target, write shards and the
    manifest; returns the manifest.

    Raises:
        ConfigError: a source path that is not its reader's layout, or a source with no usable record.
    """
    from hiwe.pointvlm.readers import readers

    out = Path(output_dir)
    (out / "data").mkdir(parents=True, exist_ok=True)
    counts, table, per_source = recipe.counts(), readers(), {}
    rendered: list[dict] = []
    for spec in recipe.sources:
        report = ReadReport()
        options = dict(spec.options)
        if spec.reader == "lerobot":
            options.setdefault("cache_dir", str(out / "images"))
        stream = table[spec.reader](spec.path, spec.name, report, n_points=recipe.n_points,
                                    **options)
        rng = np.random.default_rng([recipe.seed, zlib.crc32(spec.name.encode())])
        if progress:
            print(f"reading {spec.name} ({spec.reader}) from {spec.path} ...", flush=True)
        drawn, available = _draw(stream, counts[spec.name], rng)
        if not drawn:
            raise ConfigError(f"source {spec.name!r} ({spec.reader}, {spec.path}) gave no usable record: "
                              f"{report.as_dict()}")
        want = counts[spec.name] or len(drawn)
        extra = [drawn[int(i)] for i in rng.integers(0, len(drawn), want - len(drawn))] if want > len(drawn) else []
        rendered += [render(r, recipe.target) for r in drawn + extra]
        per_source[spec.name] = {"reader": spec.reader, "path": spec.path, "requested": counts[spec.name] or "all",
                                 "available": available, "written": len(drawn) + len(extra),
                                 "upsampled": len(extra), "report": report.as_dict()}
    order = np.random.default_rng([recipe.seed, 99]).permutation(len(rendered))
    shards = []
    for k in range(math.ceil(len(rendered) / recipe.shard_size)):
        lines = "".join(json.dumps(rendered[int(i)]) + "\n"
                        for i in order[k * recipe.shard_size:(k + 1) * recipe.shard_size])
        rel = f"data/shard-{k:05d}.jsonl"
        (out / rel).write_text(lines, encoding="utf-8")
        shards.append({"file": rel, "records": lines.count("\n"), "sha256": hashlib.sha256(lines.encode()).hexdigest()})
    manifest = {"format": FORMAT, "format_version": FORMAT_VERSION, "command": command, "recipe": recipe.name,
                "recipe_resolved": {**asdict(recipe), "target": asdict(recipe.target)}, "total": len(rendered),
                "sources": per_source, "shards": shards}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2, default=str), encoding="utf-8")
    return manifest


def read_mixture(directory: str | Path, *, verify: bool = True) -> tuple[list[dict], dict]:
    """(records in shard order, manifest) of a built mixture.

    Raises:
        ConfigError: not a mixture directory, an unknown format version, a missing shard, or (``verify``) a shard
            whose sha256 differs from the manifest's.
    """
    root = Path(directory).expanduser()
    file = root / "manifest.json"
    if not file.is_file():
        raise ConfigError(f"{root} is not a PointVLM mixture (no manifest.json; build one: hiwe data build-mixture)")
    manifest = json.loads(file.read_text(encoding="utf-8"))
    if manifest.get("format") != FORMAT or manifest.get("format_version") != FORMAT_VERSION:
        raise ConfigError(f"{file}: format {manifest.get('format')!r} version {manifest.get('format_version')!r}; "
                          f"this hiwe reads {FORMAT} version {FORMAT_VERSION}")
    records = []
    for shard in manifest["shards"]:
        path = root / shard["file"]
        if not path.is_file():
            raise ConfigError(f"{root}: shard {shard['file']} is missing")
        text = path.read_text(encoding="utf-8")
        if verify and hashlib.sha256(text.encode()).hexdigest() != shard["sha256"]:
            raise ConfigError(f"{path}: sha256 differs from the manifest's (the shard was changed)")
        records += [json.loads(line) for line in text.splitlines() if line.strip()]
    return records, manifest
