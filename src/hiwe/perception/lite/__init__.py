"""The lite pointer (issue 12): a small learned pointer and the pointing data it learns from.

This package's data side: :mod:`~hiwe.perception.lite.samples` (the sample type, answer points, the on-disk
conversation format), :mod:`~hiwe.perception.lite.appearance` (scene appearance randomisation) and
:mod:`~hiwe.perception.lite.data` (the generator of the train and held-out test splits from the task suite).
"""

from hiwe.perception.lite.appearance import (
    DEFAULT_APPEARANCE,
    HELDOUT_APPEARANCE,
    HELDOUT_TEXTURED_APPEARANCE,
    TRAIN_APPEARANCE,
    TRAIN_TEXTURED_APPEARANCE,
    AppearanceConfig,
    AppearanceDraw,
    apply_appearance,
    palettes_disjoint,
    randomized_appearance,
)
from hiwe.perception.lite.data import (
    HELDOUT_COMBOS,
    HELDOUT_INSTRUCTIONS,
    POINTING_SPLITS,
    TRAIN_LOOKS,
    build_pointing_dataset,
    generate_pointing,
    pointing_splits,
)
from hiwe.perception.lite.samples import (
    TASK_QUESTION,
    DatasetWriter,
    PointingSample,
    answer_points,
    iter_dataset,
    question,
    read_dataset,
    read_manifest,
    write_dataset,
)

__all__ = [
    "DEFAULT_APPEARANCE", "HELDOUT_APPEARANCE", "HELDOUT_COMBOS", "HELDOUT_INSTRUCTIONS",
    "HELDOUT_TEXTURED_APPEARANCE", "POINTING_SPLITS", "TASK_QUESTION", "TRAIN_APPEARANCE", "TRAIN_LOOKS",
    "TRAIN_TEXTURED_APPEARANCE", "AppearanceConfig", "AppearanceDraw", "DatasetWriter", "PointingSample",
    "answer_points", "apply_appearance", "build_pointing_dataset", "generate_pointing", "iter_dataset",
    "palettes_disjoint", "pointing_splits", "question", "randomized_appearance", "read_dataset", "read_manifest",
    "write_dataset",
]
