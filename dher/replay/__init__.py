"""Replay: the episode buffer (``buffer``), hindsight relabelling (``her``) and goal selectors
(``selectors``: uniform, CHER, MEP)."""
