"""``mpr recipe show|check``."""

from __future__ import annotations
