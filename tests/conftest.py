import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def repo_root() -> pathlib.Path:
    return ROOT


@pytest.fixture(autouse=True, scope="session")
def _state_home(tmp_path_factory):
    """`robotnav run` and `serve` keep a black box under the state dir by default: in the tests
    that is a temporary folder, not the user's ~/.local/state (inherited by subprocesses)."""
    import os

    old = os.environ.get("XDG_STATE_HOME")
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("state_home"))
    yield
    if old is None:
        os.environ.pop("XDG_STATE_HOME", None)
    else:
        os.environ["XDG_STATE_HOME"] = old
