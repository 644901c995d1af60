"""Collapsibility perception: discrepancy windows, models, training and evaluation.

* :mod:`.windows` — trials → per-foot (or whole-robot) windows of discrepancy features,
  trial-level train/test split, normalisation statistics.
* :mod:`.models` — the paper's CNN / GRU / RNN and our own four-foot causal TCN.
* :mod:`.train` — deterministic CPU training, safetensors checkpoints with model cards,
  :func:`~.train.load_model` (no pickle).
* :mod:`.evaluate` — the paper's Table 1 plus false alarms and detection latency, Figs. 4/7.

torch is imported by :mod:`.models`, :mod:`.train` and :mod:`.evaluate` only.
"""
