"""Test-wide settings (offline, headless) and fixtures. Helpers live in tests/helpers.py."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")  # nothing in the tests may reach a hub
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("WANDB_MODE", "disabled")


@pytest.fixture(scope="session")
def toy_dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("toy_ds") / "local_toy"
    from helpers import write_toy_dataset

    write_toy_dataset(root)
    return "local/toy", root
