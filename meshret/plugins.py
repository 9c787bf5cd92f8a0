"""Third-party components through the ``meshret.plugins`` entry-point group (placeholder until issue 7)."""

from __future__ import annotations

import os


def autoload() -> None:
    if os.environ.get("MESHRET_NO_PLUGINS"):
        return
