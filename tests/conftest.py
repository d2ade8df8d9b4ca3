"""Shared fixtures of the test suite."""

from __future__ import annotations

import pytest

import ads40tri


@pytest.fixture(scope="session")
def small_block_dir(tmp_path_factory):
    """A small simulated block folder (preset ``small``, seed 3), made once per session.

    Tests must not modify it; copy it first (``shutil.copytree``).

    Returns
    -------
    pathlib.Path
        The block folder.
    """
    folder = tmp_path_factory.mktemp("small_block") / "block"
    ads40tri.simulate_to_folder(folder, ads40tri.preset("small", seed=3))
    return folder
