"""Source readers of the PointVLM mixture: each reads one public source in its own published layout and yields
:class:`~hiwe.pointvlm.records.Record` s, counting (never raising on) what it must skip.

=============  =====================================================================================================
reader         layout read
=============  =====================================================================================================
``robopoint``  RoboPoint's LLaVA-style JSON (a list, or JSONL) of ``{"id", "image", "conversations"}`` whose answers
               are ``[(x, y), ...]`` normalised to [0, 1] (integers: pixels; 4-tuples: boxes, their centres and
               quarter centres taken); the answer-format sentence is cut from the question. Its answers name no
               object: the points are named ``object``. Turns whose answer holds no point are skipped.
``coco``       COCO-format instance annotations (LVIS v1, COCO): per image and category, ``n_points`` points spread
               inside the union of that category's instance masks (pycocotools decodes polygons and RLE), asked as
               "Point at the <category name>." (LVIS names' underscores become spaces). LVIS images, which carry
               ``coco_url`` instead of ``file_name``, are found by that URL's file name.
``hiwe``       this project's generated scenes (``hiwe data pointing``, one split directory): instruction, masks
               (``masks/*.npz``) and points drawn inside them; masks kept for scoring.
``roborefit``  RoboRefIt (VL-Grasp) ``final_dataset/<split>/roborefit_<split>.json``; points inside the mask.
``where2place`` Where2Place's ``point_questions.jsonl`` + ``images/`` + ``masks/NN.jpg``; points inside the mask.
``lerobot``    a LeRobot v3 dataset (Open X-Embodiment and SIMPLER are published that way): see
               :mod:`hiwe.pointvlm.lerobot`.
``llava``      LLaVA-style VQA conversations (JSON list or JSONL), verbatim, one ``<image>`` per record.
``tdiuc``      TDIUC: ``Questions/OpenEnded_mscoco_<split>2014_questions.json``, ``Annotations/mscoco_<split>2014_
               annotations.json``, ``Images/<split>2014/COCO_<split>2014_<12-digit id>.jpg``; one question and its
               most frequent answer per record.
=============  =====================================================================================================

Every reader takes ``(path, name, report, *, n_points, **options)``; a missing or unreadable image, an empty
mask, a malformed record or an unparseable answer is counted in ``report`` under its reason and skipped. A path
that is not the source's layout at all is a :class:`~hiwe.errors.ConfigError` (nothing to count).
"""

from __future__ import annotations

import json
import re
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from hiwe.errors import ConfigError, PointParseError
from hiwe.perception.formats import parse_robopoint
from hiwe.perception.oracle import spread_points
from hiwe.pointvlm.records import IMAGE_TAG, ReadReport, Record, load_mask_file

#: the answer-format sentence RoboPoint appends to its questions
ROBOPOINT_TAIL = re.compile(r"\s*Your answer should be formatted as .*$", re.DOTALL | re.IGNORECASE)
Reader = Callable[..., Iterator[Record]]


def image_size(path: Path) -> tuple[int, int]:
    """(width, height) of an image file, after checking that the file decodes (PIL ``verify``).

    Raises:
        OSError: missing, truncated or not an image.
    """
    from PIL import Image

    with Image.open(path) as im:
        size = im.size
        im.verify()
    return size


def _image(path: Path, report: ReadReport, what: str) -> tuple[int, int] | None:
    if not path.is_file():
        report.skip("missing image", f"{what}: {path}")
        return None
    try:
        return image_size(path)
    except Exception as e:  # noqa: BLE001 - any undecodable file is a corrupt image
        report.skip("corrupt image", f"{what}: {path}: {type(e).__name__}")
        return None


def mask_points(mask: np.ndarray, n: int) -> np.ndarray:
    """(<= n, 2) pixels spread inside ``mask``: farthest-point sampling from the pixel nearest its centroid (as the
    oracle pointer), eroded by a pixel where that leaves ``n``; empty for an empty mask. A function of the mask
    alone, so the same object in the same image always gets the same answer: a seeded random start would give
    identical questions different answers, an irreducible loss."""
    pts = spread_points(mask, n, 1)
    return pts if len(pts) >= n else spread_points(mask, n, 0)


def _json_records(path: Path) -> list:
    text = path.read_text(encoding="utf-8")
    if path.suffix == ".jsonl":
        out = []
        for line in text.splitlines():
            if line.strip():
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    out.append(None)  # counted as malformed by the caller
        return out
    try:
        data = json.loads(text)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not JSON ({e.msg} at line {e.lineno})") from None
    if not isinstance(data, list):
        raise ConfigError(f"{path}: expected a JSON list of conversation records")
    return data


def _turns(rec, report: ReadReport, where: str) -> list[tuple[str, str]] | None:
    conv = rec.get("conversations") if isinstance(rec, dict) else None
    if not isinstance(conv, list) or len(conv) < 2 or not all(isinstance(c, dict) for c in conv):
        report.skip("malformed record", f"{where}: no conversations")
        return None
    roles = [c.get("from") for c in conv]
    values = [c.get("value") for c in conv]
    if (len(conv) % 2 or roles != ["human", "gpt"] * (len(conv) // 2)
            or not all(isinstance(v, str) and v.strip() for v in values)):
        report.skip("malformed record", f"{where}: turns must alternate human, gpt with text")
        return None
    return [(values[i], values[i + 1]) for i in range(0, len(values), 2)]


def _strip_tag(text: str) -> str:
    return text.replace(IMAGE_TAG, "").strip()


def _conversations(path, kind: str, name: str, report: ReadReport, image_root: str | None, no_image: str
                   ) -> Iterator[tuple[int, dict, str, list[tuple[str, str]], Path]]:
    """(index, record, where, turns, image file) of a LLaVA-style JSON / JSONL file's records that have valid turns
    and an image field (the others counted: ``malformed record``, or ``no_image`` without an image)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"{kind} source {name!r}: no file {path}")
    root = Path(image_root).expanduser() if image_root else path.parent
    for i, rec in enumerate(_json_records(path)):
        where = f"{path.name} record {i}"
        turns = _turns(rec, report, where)
        if turns is None:
            continue
        if not isinstance(rec.get("image"), str):
            report.skip(no_image, where)
            continue
        yield i, rec, where, turns, root / rec["image"]


def read_robopoint(path, name: str, report: ReadReport, *, n_points: int = 5,
                   image_root: str | None = None) -> Iterator[Record]:
    """RoboPoint point records (see the module docstring); ``image_root``: where ``image`` paths are relative to
    (default: the JSON file's directory)."""
    for i, rec, where, turns, image in _conversations(path, "robopoint", name, report, image_root, "malformed record"):
        size = _image(image, report, where)
        if size is None:
            continue
        for k, (human, gpt) in enumerate(turns):
            try:
                parsed = parse_robopoint(gpt, size).all_points(5)
            except PointParseError:
                report.skip("no point answer", f"{where} turn {k}: {gpt[:60]!r}")
                continue
            pts = np.concatenate(list(parsed.values())) if parsed else np.zeros((0, 2))
            if not len(pts):
                report.skip("no point answer", f"{where} turn {k}: {gpt[:60]!r}")
                continue
            report["kept"] += 1
            yield Record(id=f"{rec.get('id', i)}#{k}", source=name, image=str(image), image_size=size,
                         instruction=ROBOPOINT_TAIL.sub("", _strip_tag(human)), points={"object": pts})


def read_coco(path, name: str, report: ReadReport, *, n_points: int = 5,
              image_root: str | None = None, min_area: float = 1.0) -> Iterator[Record]:
    """COCO / LVIS instance annotations -> point records (see the module docstring); ``image_root``: the image
    directory (default: the annotation file's); ``min_area``: masks with fewer pixels count as empty."""
    from pycocotools import mask as mask_utils

    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"coco source {name!r}: no annotation file {path}")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not JSON ({e.msg})") from None
    if not isinstance(data, dict) or not all(k in data for k in ("images", "annotations", "categories")):
        raise ConfigError(f"{path}: not COCO-format instance annotations (images, annotations, categories)")
    root = Path(image_root).expanduser() if image_root else path.parent
    cats = {c["id"]: str(c.get("name", c["id"])).replace("_", " ") for c in data["categories"] if "id" in c}
    by_image: dict = {}
    for a in data["annotations"]:
        if not isinstance(a, dict) or "image_id" not in a or a.get("category_id") not in cats:
            report.skip("malformed record", f"annotation {a.get('id') if isinstance(a, dict) else a!r}")
            continue
        by_image.setdefault(a["image_id"], {}).setdefault(a["category_id"], []).append(a)
    for img in data["images"]:
        if img.get("id") not in by_image:
            continue
        file = img.get("file_name") or str(img.get("coco_url", "")).rsplit("/", 1)[-1]
        h, w = img.get("height"), img.get("width")
        if not file or not isinstance(h, int) or not isinstance(w, int):
            report.skip("malformed record", f"image {img.get('id')}: no file name or size")
            continue
        size = _image(root / file, report, f"image {img['id']}")
        if size is None:
            continue
        if size != (w, h):
            report.skip("malformed record", f"image {img['id']}: file is {size}, annotation says {(w, h)}")
            continue
        for cat, anns in by_image[img["id"]].items():
            mask = np.zeros((h, w), bool)
            for a in anns:
                seg = a.get("segmentation")
                try:
                    if isinstance(seg, list):
                        rle = mask_utils.merge(mask_utils.frPyObjects(seg, h, w)) if seg else None
                    elif isinstance(seg, dict) and isinstance(seg.get("counts"), list):
                        rle = mask_utils.frPyObjects(seg, h, w)
                    else:
                        rle = seg
                    if rle:
                        mask |= mask_utils.decode(rle).astype(bool)
                except Exception as e:  # noqa: BLE001 - a broken polygon or RLE is a malformed record
                    report.skip("malformed record", f"annotation {a.get('id')}: segmentation: {type(e).__name__}")
            key = f"{img['id']}/{cat}"
            pts = mask_points(mask, n_points) if mask.sum() >= min_area else np.zeros((0, 2))
            if not len(pts):
                report.skip("empty mask", f"image {img['id']} category {cats[cat]!r}")
                continue
            report["kept"] += 1
            yield Record(id=key, source=name, image=str(root / file), image_size=size,
                         instruction=f"Point at the {cats[cat]}.", points={cats[cat]: pts})


def _mask_record(name: str, report: ReadReport, rid: str, image: Path, instruction: str,
                 masks: dict[str, tuple[Path, str | None, float]], n_points: int) -> Record | None:
    size = _image(image, report, rid)
    if size is None:
        return None
    points, specs = {}, {}
    for obj, (file, key, threshold) in masks.items():
        try:
            mask = load_mask_file(file, key, threshold)
        except Exception as e:  # noqa: BLE001 - unreadable mask file
            report.skip("corrupt mask", f"{rid}: {file}: {type(e).__name__}")
            return None
        if mask.shape != (size[1], size[0]):
            report.skip("malformed record", f"{rid}: mask {mask.shape} vs image {size}")
            return None
        pts = mask_points(mask, n_points)
        if not len(pts):
            report.skip("empty mask", f"{rid}: {obj!r}")
            return None
        points[obj] = pts
        specs[obj] = f"{file}:{key}" if key is not None else f"{file}@{threshold:g}"
    report["kept"] += 1
    return Record(id=rid, source=name, image=str(image), image_size=size, instruction=instruction, points=points,
                  masks=specs)


def read_hiwe(path, name: str, report: ReadReport, *, n_points: int = 5) -> Iterator[Record]:
    """One split directory of ``hiwe data pointing`` -> point records with their masks."""
    root = Path(path).expanduser()
    data = root / "data.jsonl"
    if not data.is_file():
        raise ConfigError(f"hiwe source {name!r}: {root} is not a hiwe-pointing split (no data.jsonl)")
    for i, line in enumerate(data.read_text(encoding="utf-8").splitlines()):
        try:
            rec = json.loads(line)
            file = root / rec["masks"]
            with np.load(file) as z:
                names = list(z.files)
            masks = {n: (file, n, 0.0) for n in names}
            image, instruction = root / rec["image"], str(rec["instruction"])
        except (json.JSONDecodeError, KeyError, TypeError, OSError, ValueError) as e:
            report.skip("malformed record", f"data.jsonl line {i + 1}: {type(e).__name__}: {e}")
            continue
        out = _mask_record(name, report, str(rec.get("id", i)), image, instruction, masks, n_points)
        if out is not None:
            yield out


def read_roborefit(path, name: str, report: ReadReport, *, n_points: int = 5,
                   split: str = "train") -> Iterator[Record]:
    """RoboRefIt ``split`` -> point records named by their expression, masks kept."""
    from hiwe.perception.datasets import _roborefit_root

    root = _roborefit_root(Path(path).expanduser())
    ann = root / split / f"roborefit_{split}.json"
    if not ann.is_file():
        raise ConfigError(f"roborefit source {name!r}: no {ann}")
    bases = [root.parent, root, root.parent.parent]

    def find(rel: str) -> Path:
        rel_path = Path(str(rel).replace("\\", "/"))
        return next((b / rel_path for b in bases if (b / rel_path).is_file()), bases[0] / rel_path)

    for i, rec in enumerate(_json_records(ann)):
        if not isinstance(rec, dict) or not all(isinstance(rec.get(k), str) for k in ("text", "rgb_path", "mask_path")):
            report.skip("malformed record", f"{ann.name} record {i}: needs text, rgb_path and mask_path")
            continue
        text, mask_file = rec["text"].strip(), find(rec["mask_path"])
        if not mask_file.is_file():
            report.skip("missing mask", f"{ann.name} record {i}: {rec['mask_path']}")
            continue
        out = _mask_record(name, report, f"{split}/{i}", find(rec["rgb_path"]), text,
                           {text: (mask_file, None, 0.0)}, n_points)
        if out is not None:
            yield out


def read_where2place(path, name: str, report: ReadReport, *, n_points: int = 5,
                     questions: str = "point_questions.jsonl") -> Iterator[Record]:
    """Where2Place questions -> point records (the free space is named ``free space``), masks kept."""
    root = Path(path).expanduser()
    qfile = root / questions
    if not qfile.is_file():
        raise ConfigError(f"where2place source {name!r}: {root} has no {questions}")
    for idx, q in enumerate(_json_records(qfile)):
        if not isinstance(q, dict) or not isinstance(q.get("image"), str) or not isinstance(q.get("text"), str):
            report.skip("malformed record", f"{questions} line {idx + 1}: needs image and text")
            continue
        qid = q.get("question_id", idx)
        mask = next((p for p in (root / "masks" / f"{idx:02d}.jpg", root / "masks" / f"{qid}.jpg",
                                 root / "masks" / f"{qid}.png") if p.is_file()), None)
        if mask is None:
            report.skip("missing mask", f"{questions} line {idx + 1}: masks/{idx:02d}.jpg")
            continue
        image = next((p for p in (root / "images" / q["image"], root / q["image"]) if p.is_file()),
                     root / "images" / q["image"])
        out = _mask_record(name, report, str(qid), image, ROBOPOINT_TAIL.sub("", q["text"]).strip(),
                           {"free space": (mask, None, 127.5)}, n_points)
        if out is not None:
            yield out


def read_llava(path, name: str, report: ReadReport, *, n_points: int = 5,
               image_root: str | None = None) -> Iterator[Record]:
    """LLaVA-style conversations -> vqa records (text-only records and records with several images skipped)."""
    for i, rec, where, turns, image in _conversations(path, "llava", name, report, image_root, "no image"):
        tags = sum(h.count(IMAGE_TAG) for h, _ in turns) + sum(g.count(IMAGE_TAG) for _, g in turns)
        if tags != 1 or IMAGE_TAG not in turns[0][0]:
            report.skip("malformed record", f"{where}: {tags} image tags (one, in the first question, expected)")
            continue
        size = _image(image, report, where)
        if size is None:
            continue
        report["kept"] += 1
        yield Record(id=str(rec.get("id", i)), source=name, image=str(image), image_size=size,
                     kind="vqa", turns=[(_strip_tag(h), g.strip()) for h, g in turns])


def read_tdiuc(path, name: str, report: ReadReport, *, n_points: int = 5,
               split: str = "train") -> Iterator[Record]:
    """TDIUC ``split`` (train or val) -> vqa records of one question and its most frequent answer."""
    root = Path(path).expanduser()
    qfile = root / "Questions" / f"OpenEnded_mscoco_{split}2014_questions.json"
    afile = root / "Annotations" / f"mscoco_{split}2014_annotations.json"
    if not qfile.is_file() or not afile.is_file():
        raise ConfigError(f"tdiuc source {name!r}: {root} lacks {qfile.relative_to(root)} or "
                          f"{afile.relative_to(root)}")
    try:
        questions = json.loads(qfile.read_text(encoding="utf-8"))["questions"]
        annotations = json.loads(afile.read_text(encoding="utf-8"))["annotations"]
    except (json.JSONDecodeError, KeyError, TypeError) as e:
        raise ConfigError(f"tdiuc source {name!r}: unreadable question or annotation file ({e})") from None
    answers = {a.get("question_id"): a for a in annotations if isinstance(a, dict)}
    for i, q in enumerate(questions):
        a = answers.get(q.get("question_id")) if isinstance(q, dict) else None
        texts = [x.get("answer") for x in (a or {}).get("answers", []) if isinstance(x, dict)]
        texts = [t.strip() for t in texts if isinstance(t, str) and t.strip()]
        if not isinstance(q, dict) or not isinstance(q.get("question"), str) or not texts or "image_id" not in q:
            report.skip("malformed record", f"question {i}: no question, image or answer")
            continue
        image = root / "Images" / f"{split}2014" / f"COCO_{split}2014_{int(q['image_id']):012d}.jpg"
        size = _image(image, report, f"question {q['question_id']}")
        if size is None:
            continue
        answer = Counter(texts).most_common(1)[0][0]
        report["kept"] += 1
        yield Record(id=str(q["question_id"]), source=name, image=str(image), image_size=size, kind="vqa",
                     turns=[(q["question"].strip(), "It does not apply to this image." if answer == "doesnotapply"
                             else answer)])


def readers() -> dict[str, Reader]:
    """Reader name -> reader (the recipe's ``reader:`` values)."""
    from hiwe.pointvlm.lerobot import read_lerobot

    return {"robopoint": read_robopoint, "coco": read_coco, "hiwe": read_hiwe, "roborefit": read_roborefit,
            "where2place": read_where2place, "lerobot": read_lerobot, "llava": read_llava, "tdiuc": read_tdiuc}
