"""Evaluation on the predefined goals: success tables, videos, training-time comparisons."""
