"""Shared test set-up: offscreen rendering through EGL unless the caller chose otherwise."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def demo_store(tmp_path_factory):
    """A demonstration store with one recorded episode: the PRIVILEGED reference solution of pick_and_lift, seed 0,
    32-pixel front and wrist cameras (hiwe collect)."""
    from hiwe.demos.collect import CollectConfig, collect

    root = tmp_path_factory.mktemp("demos")
    report = collect(CollectConfig(task="pick_and_lift", episodes=1, source="reference", image_size=32,
                                   cameras=("front", "wrist"), formats=(), output_dir=str(root), progress=False))
    assert report["episodes"] == 1 and report["attempts"] == 1
    return root


@pytest.fixture(scope="session")
def demo_episode(demo_store):
    """The recorded episode of :func:`demo_store`."""
    from hiwe.demos.collect import stored_episodes
    from hiwe.demos.episode import Episode

    return Episode.load(stored_episodes(demo_store)[0])
