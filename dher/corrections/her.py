"""HER (Andrychowicz et al. 2017): relabelled rows enter the update as they are."""

from __future__ import annotations

from .base import Correction


class HER(Correction):
    """No correction."""

    @classmethod
    def label(cls, cfg: dict) -> str:
        return "HER"
