"""Where the project's data lives: `dbc/`, `model/` and `scenarios/` beside the package.

The data stays in the checkout, where users read and replace it, so the package is installed
from there (``pip install -e .``, as ``scripts/setup`` does).
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DBC_DIR = ROOT / "dbc"
MODEL_DIR = ROOT / "model"
SCENARIOS_DIR = ROOT / "scenarios"
