"""One recorded episode (the PRIVILEGED reference solution of pick_and_lift, 32-pixel front and wrist cameras)
shared by the demonstration tests."""

from __future__ import annotations

import pytest

from hiwe.demos.collect import CollectConfig, collect, stored_episodes
from hiwe.demos.episode import Episode

CAMS = ("front", "wrist")


@pytest.fixture(scope="session")
def store(tmp_path_factory):
    root = tmp_path_factory.mktemp("demos")
    report = collect(CollectConfig(task="pick_and_lift", episodes=1, source="reference", image_size=32, cameras=CAMS,
                                   formats=(), output_dir=str(root), progress=False))
    assert report["episodes"] == 1 and report["attempts"] == 1
    return root


@pytest.fixture(scope="session")
def episode(store) -> Episode:
    return Episode.load(stored_episodes(store)[0])
