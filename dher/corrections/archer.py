"""ARCHER (Lanka & Wu 2018): real and hindsight rewards scaled by different factors; the
decision on which factor goes where is in the package docstring."""

from __future__ import annotations

import numpy as np

from ..replay.her import Batch
from .base import Context, Correction


def archer_rewards(reward: np.ndarray, relabelled: np.ndarray, lambda_real: float, lambda_hindsight: float):
    """Real rows' reward times lambda_real, hindsight rows' times lambda_hindsight."""
    return np.where(relabelled, lambda_hindsight * reward, lambda_real * reward).astype(np.float32)


class ARCHER(Correction):
    fields = ("archer_",)

    @classmethod
    def label(cls, cfg: dict) -> str:
        lams = (cfg.get("archer_lambda_real", 2.0), cfg.get("archer_lambda_hindsight", 1.0))
        return "ARCHER" if lams == (2.0, 1.0) else f"ARCHER (lambda {lams[0]:g} / {lams[1]:g})"

    def _factors(self) -> tuple[float, float]:
        return self.cfg.archer_lambda_real, self.cfg.archer_lambda_hindsight

    def reward_range(self, low: float, high: float) -> tuple[float, float]:
        lams = self._factors()
        return min(lam * low for lam in lams), max(lam * high for lam in lams)

    def reward_scale(self, batch: Batch) -> np.ndarray:
        lam_real, lam_hindsight = self._factors()
        return np.where(batch.relabelled, lam_hindsight, lam_real)

    def apply(self, batch: Batch, ctx: Context) -> dict[str, float]:
        batch.reward = archer_rewards(batch.reward, batch.relabelled, *self._factors())
        return {}
