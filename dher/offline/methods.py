"""The offline methods of the paper's Table 7 and Figure 6, by name, as OfflineConfig overrides,
with their table labels (used by ``dher offline-compare`` and by the reports)."""

#: The methods of Table 7 and Figure 6 as OfflineConfig overrides.
METHODS: dict[str, dict] = {
    "bc": {"algo": "bc"},
    "bcq": {"algo": "bcq"},
    "bear": {"algo": "bear"},
    "brac": {"algo": "brac", "brac_variant": "v"},
    "brac_p": {"algo": "brac", "brac_variant": "p"},
    "gc": {"algo": "brac", "goal_conditioned": True, "correction": "her"},
    "dh": {"algo": "brac", "goal_conditioned": True, "correction": "decayed"},
    # not in the paper: the decay on BRAC-v's penalised value (m = 1 is exactly "gc"), and a floor on m
    "dh_v": {"algo": "brac", "goal_conditioned": True, "correction": "decayed", "dh_value_penalty": True},
    "dh_floor": {"algo": "brac", "goal_conditioned": True, "correction": "decayed", "dh_min": 1e-3},
}
LABELS = {"bc": "BC", "bcq": "BCQ", "bear": "BEAR", "brac": "BRAC-v", "brac_p": "BRAC-p",
          "gc": "goal-conditioned BRAC (no DH)", "dh": "offline Decayed-HER",
          "dh_v": "offline DH on BRAC-v's value", "dh_floor": "offline DH, m >= 1e-3"}
#: The goal-conditioned methods (goal success is reported for them) and their curve labels in Figure 6.
GOAL_METHODS = {"gc": "without DH", "dh": "with DH", "dh_v": "with DH on BRAC-v's value",
                "dh_floor": "with DH, m >= 1e-3"}
SUBSETS = ("medium", "medium-replay", "medium-expert")
