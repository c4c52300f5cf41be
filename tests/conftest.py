"""Shared helpers of the test suite."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
