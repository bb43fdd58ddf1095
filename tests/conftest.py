"""Test configuration: headless matplotlib for the human render mode."""

import os

os.environ.setdefault("MPLBACKEND", "Agg")
