"""PointVLM training: the paper's data mixture and supervised fine-tuning of Qwen-VL checkpoints.

- :mod:`~hiwe.pointvlm.records`: the one record every source reader yields, rendered for a model family's
  coordinate convention;
- :mod:`~hiwe.pointvlm.readers` and :mod:`~hiwe.pointvlm.lerobot`: one reader per public source, each in the
  source's own layout (RoboPoint, COCO / LVIS, LeRobot v3, this project's generated scenes, RoboRefIt,
  Where2Place, LLaVA-style VQA, TDIUC), counting and skipping broken records;
- :mod:`~hiwe.pointvlm.mixture`: ``hiwe data build-mixture``, a recipe -> sharded JSONL + manifest (the paper's
  mixture and Table 3's ablations are named recipes);
- :mod:`~hiwe.pointvlm.batches`, :mod:`~hiwe.pointvlm.sft`, :mod:`~hiwe.pointvlm.evaluate`,
  :mod:`~hiwe.pointvlm.export`: ``hiwe train pointvlm``.

Nothing here imports torch or transformers at import time.
"""
