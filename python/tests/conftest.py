import os
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def in_repo_root(monkeypatch):
    """Scenes name their includes relative to themselves; the tests name scenes from the repo root."""
    monkeypatch.chdir(ROOT)


def parallax_bin() -> str:
    exe = os.environ.get("PARALLAX_BIN", str(ROOT / "target" / "release" / "parallax"))
    if not os.path.exists(exe):
        pytest.fail(f"{exe} missing: build it with `cargo build --release` (or set PARALLAX_BIN)")
    return exe
