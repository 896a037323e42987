"""Small files in each source's real layout, with broken records, for the reader and mixture tests."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
from PIL import Image


def image(path: Path, size=(64, 48), color=(200, 30, 30)) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    arr = np.zeros((size[1], size[0], 3), np.uint8)
    arr[...] = color
    arr[10:20, 10:30] = (250, 250, 250)
    Image.fromarray(arr).save(path)
    return path


def corrupt(path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"\x89PNG\r\n\x1a\nthis is not a png")
    return path


def robopoint(root: Path) -> Path:
    """robopoint.json: 2 good records (points; a box), a VQA turn, a missing and a corrupt image, a bad record."""
    image(root / "images" / "a.png", (200, 100))
    image(root / "images" / "b.png", (200, 100))
    corrupt(root / "images" / "bad.png")
    tail = (" Your answer should be formatted as a list of tuples, i.e. [(x1, y1), (x2, y2), ...], where each tuple "
            "contains the x and y coordinates of a point satisfying the conditions above.")
    recs = [
        {"id": "a", "image": "a.png", "conversations": [
            {"from": "human", "value": "<image>\nLocate several points on the red cup." + tail},
            {"from": "gpt", "value": "[(0.5, 0.5), (0.25, 0.75)]"}]},
        {"id": "b", "image": "b.png", "conversations": [
            {"from": "human", "value": "<image>\nFind the free space left of the plate." + tail},
            {"from": "gpt", "value": "[(0.1, 0.2, 0.3, 0.4)]"},
            {"from": "human", "value": "What colour is the plate?"}, {"from": "gpt", "value": "white"}]},
        {"id": "c", "image": "missing.png", "conversations": [
            {"from": "human", "value": "<image>\nPoint at it."}, {"from": "gpt", "value": "[(0.5, 0.5)]"}]},
        {"id": "d", "image": "bad.png", "conversations": [
            {"from": "human", "value": "<image>\nPoint at it."}, {"from": "gpt", "value": "[(0.5, 0.5)]"}]},
        {"id": "e", "image": "a.png", "conversations": [{"from": "gpt", "value": "[(0.5, 0.5)]"}]},
    ]
    (root / "robopoint.json").write_text(json.dumps(recs))
    return root / "robopoint.json"


def coco(root: Path) -> Path:
    """LVIS-style annotations: a polygon, an uncompressed RLE, an empty segmentation, a missing image."""
    image(root / "images" / "000000000001.jpg", (40, 30))
    image(root / "images" / "000000000002.jpg", (40, 30))
    rle = np.zeros((30, 40), np.uint8)
    rle[5:15, 20:30] = 1
    counts, flat, cur, run = [], rle.flatten(order="F"), 0, 0
    for v in flat:
        if v != cur:
            counts.append(run)
            cur, run = v, 0
        run += 1
    counts.append(run)
    data = {
        "images": [{"id": 1, "width": 40, "height": 30, "coco_url": "http://images.cocodataset.org/x/000000000001.jpg"},
                   {"id": 2, "width": 40, "height": 30, "file_name": "000000000002.jpg"},
                   {"id": 3, "width": 40, "height": 30, "file_name": "000000000003.jpg"}],
        "categories": [{"id": 7, "name": "coffee_mug"}, {"id": 8, "name": "plate"}],
        "annotations": [
            {"id": 1, "image_id": 1, "category_id": 7, "segmentation": [[2, 2, 12, 2, 12, 12, 2, 12]]},
            {"id": 2, "image_id": 1, "category_id": 8, "segmentation": {"size": [30, 40], "counts": counts}},
            {"id": 3, "image_id": 2, "category_id": 7, "segmentation": []},
            {"id": 4, "image_id": 3, "category_id": 7, "segmentation": [[2, 2, 12, 2, 12, 12]]},
            {"id": 5, "image_id": 2, "category_id": 99, "segmentation": []},
        ]}
    (root / "lvis.json").write_text(json.dumps(data))
    return root / "lvis.json"


def llava(root: Path) -> Path:
    """VQA conversations: 2 good (one multi-turn), text-only, two image tags, wrong roles."""
    image(root / "coco" / "x.jpg")
    recs = [
        {"id": "1", "image": "coco/x.jpg", "conversations": [
            {"from": "human", "value": "<image>\nWhat is on the table?"}, {"from": "gpt", "value": "A red cup."}]},
        {"id": "2", "image": "coco/x.jpg", "conversations": [
            {"from": "human", "value": "What colour is it?\n<image>"}, {"from": "gpt", "value": "Red."},
            {"from": "human", "value": "Is it full?"}, {"from": "gpt", "value": "No."}]},
        {"id": "3", "conversations": [{"from": "human", "value": "Hi"}, {"from": "gpt", "value": "Hello"}]},
        {"id": "4", "image": "coco/x.jpg", "conversations": [
            {"from": "human", "value": "<image>\n<image>\nCompare."}, {"from": "gpt", "value": "Same."}]},
        {"id": "5", "image": "coco/x.jpg", "conversations": [
            {"from": "gpt", "value": "<image>\nx"}, {"from": "human", "value": "y"}]},
    ]
    (root / "llava.json").write_text(json.dumps(recs))
    return root / "llava.json"


def tdiuc(root: Path) -> Path:
    """TDIUC train split: 2 good questions (one absurd), one without answers, one with a missing image."""
    for i in (9, 25):
        image(root / "Images" / "train2014" / f"COCO_train2014_{i:012d}.jpg")
    qs = [{"image_id": 9, "question": "How many cups?", "question_id": 90},
          {"image_id": 25, "question": "What is the giraffe eating?", "question_id": 250},
          {"image_id": 9, "question": "Is it raining?", "question_id": 91},
          {"image_id": 77, "question": "What colour?", "question_id": 770}]
    ans = [{"question_id": 90, "image_id": 9, "question_type": "counting",
            "answers": [{"answer": "2", "answer_confidence": "yes", "answer_id": 1}]},
           {"question_id": 250, "image_id": 25, "question_type": "absurd",
            "answers": [{"answer": "doesnotapply", "answer_confidence": "yes", "answer_id": 1}]},
           {"question_id": 91, "image_id": 9, "question_type": "yes/no", "answers": []},
           {"question_id": 770, "image_id": 77, "question_type": "color", "answers": [{"answer": "red"}]}]
    (root / "Questions").mkdir(parents=True)
    (root / "Annotations").mkdir(parents=True)
    (root / "Questions" / "OpenEnded_mscoco_train2014_questions.json").write_text(json.dumps({"questions": qs}))
    (root / "Annotations" / "mscoco_train2014_annotations.json").write_text(json.dumps({"annotations": ans}))
    return root


def roborefit(root: Path) -> Path:
    """final_dataset/train with Windows paths: 1 good, an empty mask, a missing mask, a record without text."""
    base = root / "data"
    image(base / "final_dataset" / "train" / "image" / "0.png", (32, 24))
    m = np.zeros((24, 32), np.uint8)
    m[4:12, 4:12] = 255
    (base / "final_dataset" / "train" / "mask").mkdir(parents=True)
    Image.fromarray(m).save(base / "final_dataset" / "train" / "mask" / "0.png")
    Image.fromarray(np.zeros_like(m)).save(base / "final_dataset" / "train" / "mask" / "1.png")
    recs = [{"text": "the white box", "bbox": [4, 4, 12, 12], "rgb_path": "final_dataset\\train\\image\\0.png",
             "depth_path": "x", "mask_path": "final_dataset\\train\\mask\\0.png"},
            {"text": "the cup", "rgb_path": "final_dataset\\train\\image\\0.png", "mask_path":
             "final_dataset\\train\\mask\\1.png"},
            {"text": "the jar", "rgb_path": "final_dataset\\train\\image\\0.png", "mask_path":
             "final_dataset\\train\\mask\\9.png"},
            {"rgb_path": "final_dataset\\train\\image\\0.png", "mask_path": "final_dataset\\train\\mask\\0.png"}]
    (base / "final_dataset" / "train" / "roborefit_train.json").write_text(json.dumps(recs))
    return root


def where2place(root: Path) -> Path:
    """2 questions: one with its mask, one without."""
    image(root / "images" / "00.jpg", (32, 24))
    image(root / "images" / "01.jpg", (32, 24))
    m = np.zeros((24, 32), np.uint8)
    m[2:20, 2:10] = 255
    (root / "masks").mkdir(parents=True)
    Image.fromarray(m).save(root / "masks" / "00.jpg")
    lines = [{"question_id": 0, "image": "00.jpg", "category": "vacant",
              "text": "Find a spot left of the mug. Your answer should be formatted as a list of tuples."},
             {"question_id": 1, "image": "01.jpg", "category": "vacant", "text": "Find a spot."}]
    (root / "point_questions.jsonl").write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    return root


def lerobot(root: Path, episodes: int = 2, frames: int = 4) -> Path:
    """A LeRobot v3 dataset (images in the parquet as struct<bytes, path>), one corrupt frame, and a points file
    with one good and one malformed annotation."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    (root / "meta" / "episodes" / "chunk-000").mkdir(parents=True)
    (root / "data" / "chunk-000").mkdir(parents=True)
    info = {"codebase_version": "v3.0", "fps": 10, "robot_type": "panda", "chunks_size": 1000,
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet", "video_path": None,
            "features": {"observation.images.front": {"dtype": "image", "shape": [48, 64, 3],
                                                      "names": ["height", "width", "channel"]},
                         "timestamp": {"dtype": "float32", "shape": [1]},
                         "frame_index": {"dtype": "int64", "shape": [1]},
                         "episode_index": {"dtype": "int64", "shape": [1]},
                         "task_index": {"dtype": "int64", "shape": [1]}},
            "total_episodes": episodes, "total_frames": episodes * frames, "total_tasks": 2}
    (root / "meta" / "info.json").write_text(json.dumps(info))
    tasks = pa.table({"task_index": pa.array([0, 1], pa.int64()), "task": ["pick up the cup", "open the drawer"]})
    pq.write_table(tasks, root / "meta" / "tasks.parquet")
    rows = {k: [] for k in ("observation.images.front", "timestamp", "frame_index", "episode_index", "task_index")}
    for ep in range(episodes):
        for fr in range(frames):
            buf = io.BytesIO()
            Image.fromarray(np.full((48, 64, 3), 40 * fr, np.uint8)).save(buf, format="PNG")
            data = b"broken" if (ep, fr) == (1, 0) else buf.getvalue()
            rows["observation.images.front"].append({"bytes": data, "path": None})
            rows["timestamp"].append(fr / 10)
            rows["frame_index"].append(fr)
            rows["episode_index"].append(ep)
            rows["task_index"].append(ep % 2)
    pq.write_table(pa.table(rows), root / "data" / "chunk-000" / "file-000.parquet")
    notes = [{"episode_index": 0, "frame_index": 2, "instruction": "Point at the cup.",
              "points": {"cup": [[10, 12], [14, 15], [12, 18]]}},
             {"episode_index": 0, "frame_index": 3, "instruction": "Point at the cup."}]
    (root / "points.jsonl").write_text("\n".join(json.dumps(x) for x in notes) + "\n")
    return root


def hiwe_split(root: Path, n: int = 6, size: int = 48, corners: bool = False) -> Path:
    """A hiwe-pointing split of ``n`` synthetic samples (a red or blue 12-pixel square on grey, at a random place,
    asked as "Point at the red block number 3.", or with ``corners`` in one of the four corners, each corner its own
    kind of object: "Point at the red brick."), written by the project's own writer."""
    from hiwe.perception.lite.samples import PointingSample, write_dataset

    rng = np.random.default_rng(0)
    quarters = [(6, 6), (size - 18, 6), (6, size - 18), (size - 18, size - 18)]
    samples = []
    for i in range(n):
        img = np.full((size, size, 3), 90, np.uint8)
        u, v = quarters[(i // 2) % 4] if corners else (int(x) for x in rng.integers(4, size - 16, 2))
        img[v:v + 12, u:u + 12] = (220, 40, 40) if i % 2 else (40, 40, 220)
        mask = np.zeros((size, size), bool)
        mask[v:v + 12, u:u + 12] = True
        name = "red block" if i % 2 else "blue block"
        if corners:  # each corner its own kind of object: the answer's name then tells where its points go
            name = f"{'red' if i % 2 else 'blue'} {('block', 'cube', 'brick', 'tile')[(i // 2) % 4]}"
        instruction = f"Point at the {name}." if corners else f"Point at the {name} number {i}."
        samples.append(PointingSample(image=img, instruction=instruction,
                                      targets={name: mask}, kind="refer", category="name", source=f"synthetic {i}"))
    write_dataset(root, samples, version="test")
    return root
