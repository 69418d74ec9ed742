"""Where the project's data lives: `dbc/`, `model/` and `scenarios/`, found through the package.

``epc_hil/data`` links to the checkout's top-level folders, and holds copies of them in an
installed wheel, so the same paths serve an editable install, a ``pip install .`` and any
working directory. Paths are resolved, so that messages name the checkout's own files.
"""

from pathlib import Path

DATA = Path(__file__).resolve().parent / "data"
DBC_DIR = (DATA / "dbc").resolve()
MODEL_DIR = (DATA / "model").resolve()
SCENARIOS_DIR = (DATA / "scenarios").resolve()
