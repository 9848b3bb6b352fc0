"""Shared test settings: a headless matplotlib backend and small arms."""

import matplotlib

matplotlib.use("Agg")
