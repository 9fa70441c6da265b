"""Where the bundled data lives: the repository's ``data/`` folder, installed as ``optcover.data``."""

from __future__ import annotations

from pathlib import Path


def data_dir() -> Path:
    """Folder of the bundled tank and robots (``data/`` in the repository)."""
    try:
        from importlib.resources import files

        path = Path(str(files("optcover.data")))
        if (path / "tank.stl").exists():
            return path
    except (ImportError, ModuleNotFoundError, TypeError):
        pass
    return Path(__file__).resolve().parents[1] / "data"
