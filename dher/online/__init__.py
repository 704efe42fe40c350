"""Online training: the run config (``config``), the trainer (``train``), the env group that
steps envs here or in worker processes (``vecenv``), rollouts (``rollout``) and the value-bias
diagnostic (``diagnostic``)."""
