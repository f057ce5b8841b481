"""Where the plants' MJCF files live and how they are loaded.

Models are package files named `<kind>_v<version>.xml` (models/husky_v1.xml, …), so a changed
model gets a new file name and old recordings keep naming the model they ran on. Nothing is
ever downloaded; a missing file is a `PlantError` naming the file that was expected.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from dqpid.errors import PlantError

MODELS_DIR = Path(__file__).resolve().parent / "models"


def model_path(kind: str, version: int) -> Path:
    """Path of the MJCF file for a plant kind and model version."""
    return MODELS_DIR / f"{kind}_v{version}.xml"


def load_model(kind: str, version: int) -> mujoco.MjModel:
    """A fresh MjModel (callers mutate it for plant changes, so it is never shared)."""
    path = model_path(kind, version)
    if not path.is_file():
        known = sorted(p.name for p in MODELS_DIR.glob(f"{kind}_v*.xml"))
        raise PlantError(f"no model file {path.name} for {kind} v{version}; found {known}")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:  # MuJoCo reports XML and compile errors as ValueError
        raise PlantError(f"cannot compile {path.name}: {exc}") from None
