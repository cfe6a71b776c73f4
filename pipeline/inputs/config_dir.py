"""Where the project's own rover configs live: ``configs/rovers/NAME.yaml`` (a station's ``rover_config`` names
one of them, or a file inside its archive)."""

from pathlib import Path

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs" / "rovers"
